"""The tests mirror the package layout (issue 16 item 7): every test folder is named after the
package or subpackage it tests, so the tests of a module are found where the module is."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# test folder -> what it tests, where the name is not a hydroarm_control subpackage
OTHER = {
    "sim": ROOT / "hydroarm_sim",
    "contract": ROOT / "hydroarm_msgs_py",
    "launch": ROOT / "launch",  # the launch files and hydroarm_control/launcher
}


def test_every_test_folder_is_named_after_what_it_tests() -> None:
    folders = sorted(p for p in (ROOT / "test").iterdir()
                     if p.is_dir() and (p / "__init__.py").exists())
    assert folders
    stray = [p.name for p in folders
             if not OTHER.get(p.name, ROOT / "hydroarm_control" / p.name).is_dir()]
    assert not stray, f"test folders that mirror no package: {stray}"
