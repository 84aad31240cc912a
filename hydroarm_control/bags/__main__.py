"""`python -m hydroarm_control.bags ...` is `hydroarm-bag ...`."""

from hydroarm_control.bags.cli import main

raise SystemExit(main())
