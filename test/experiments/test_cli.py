"""hydroarm-experiments fails with one clear line and a distinct exit code."""

from __future__ import annotations

from pathlib import Path

import pytest

from hydroarm_control.experiments.cli import main


def test_a_bad_protocol_file_is_exit_code_2_naming_key_and_file(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture
                                                                ) -> None:
    bad = tmp_path / "p.yaml"
    bad.write_text("schema_version: 1\nprotocol: {name: x}\n")
    assert main(["--protocol", str(bad), "--bags-dir", str(tmp_path / "b"),
                 "--out", str(tmp_path / "r.md")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ERROR: ") and str(bad) in err
    assert "protocol.q_max_lpm" in err and "required" in err


def test_a_missing_protocol_name_is_exit_code_2(tmp_path: Path,
                                                capsys: pytest.CaptureFixture) -> None:
    assert main(["--protocol", "no_such_protocol", "--out", str(tmp_path / "r.md")]) == 2
    assert "no_such_protocol" in capsys.readouterr().err


def test_skip_runs_without_bags_is_exit_code_1_naming_the_bag(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture
                                                              ) -> None:
    assert main(["--quick", "--skip-runs", "--bags-dir", str(tmp_path / "none"),
                 "--out", str(tmp_path / "r.md")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("ERROR: ") and str(tmp_path / "none") in err
    assert not (tmp_path / "r.md").exists()


def test_jobs_must_be_positive(tmp_path: Path) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--jobs", "0"])
    assert info.value.code == 2
