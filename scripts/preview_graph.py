"""The preview method in the simulated node graph: the in-process composed chain and the
simulated plant (hydroarm_control.experiments.inprocess), 12 s of the config's circle from
t = 1 s, one bag per method (docs/preview.md). Then:

    python scripts/preview_graph.py pseudo_inverse,optimal,preview
    hydroarm-bag compare /tmp/pv_bags/pseudo_inverse /tmp/pv_bags/optimal /tmp/pv_bags/preview \
        --reference /tmp/pv_bags/pseudo_inverse --window 6:11 --optimum
"""

import sys
import time

from hydroarm_control.experiments.inprocess import InProcessRun, run_inprocess

OUT = sys.argv[2] if len(sys.argv) > 2 else "/tmp/pv_bags"
for m in sys.argv[1].split(","):
    t0 = time.perf_counter()
    run_inprocess(InProcessRun(duration_s=12.0, method=m, target_start_s=1.0,
                                   bag=f"{OUT}/{m}"))
    print(m, "done", round(time.perf_counter() - t0, 1), "s", flush=True)
