"""The Section 4 protocol files load into the paper's settings, and bad files fail clearly."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from hydroarm_control.experiments.protocol import load_protocol, load_protocols
from hydroarm_control.model.errors import ConfigError

LPM = 1e-3 / 60.0
SHIPPED = Path(__file__).resolve().parents[2] / "config" / "experiments"


def test_section_4_2_holds_the_papers_settings() -> None:
    p = load_protocol(SHIPPED / "section_4_2.yaml")
    assert p.q_max == pytest.approx(26.5e-3 / 60.0)
    assert p.supply_pressure == pytest.approx(12e6)
    assert p.center == (0.0, 1.4, 1.4) and p.radius == 0.4 and p.omega == 1.27
    assert p.control_period == 0.01
    assert p.start_joints == pytest.approx(
        tuple(math.radians(d) for d in (0, -30, 0, 60, 0, 0, 0)))
    assert (p.algorithm_start, p.algorithm_end) == (10.0, 40.0)
    assert p.analysis_window == (10.0, 40.0)
    # the stable period of Figures 11/14 starts after the approach and ends before the stop
    assert 10.0 < p.path_window[0] < p.path_window[1] < 40.0
    assert [r.method for r in p.runs if r.role == "method"] == [
        "pseudo_inverse", "flow_optimization", "optimal"]
    # the ablations switch one gain off each and are otherwise the method itself
    ablations = {r.name: r for r in p.runs if r.role == "ablation"}
    assert ablations["flow_optimization_k0"].parameters == {"k": 0.0}
    assert ablations["flow_optimization_km0"].parameters == {"k_m": 0.0}
    assert all(r.method == "flow_optimization" for r in ablations.values())


def test_section_4_3_is_4_2_with_the_saturating_pump() -> None:
    a = load_protocol(SHIPPED / "section_4_2.yaml")
    b = load_protocol(SHIPPED / "section_4_3.yaml")
    assert b.q_max == pytest.approx(17 * LPM) and b.q_f == pytest.approx(15 * LPM)
    for attr in ("supply_pressure", "control_period", "start_joints", "center", "radius", "omega",
                 "algorithm_start", "algorithm_end", "analysis_window"):
        assert getattr(a, attr) == getattr(b, attr), attr
    methods = [r.method for r in b.runs if r.role == "method"]
    assert methods == ["pseudo_inverse", "anti_saturation", "anti_saturation_flow_optimization",
                       "optimal"]
    unlimited = [r for r in b.runs if r.role == "unsaturated"]
    assert len(unlimited) == 1 and unlimited[0].method == "pseudo_inverse"
    # "unlimited": well above the paper's 23.5 L/min unsaturated peak
    assert b.run_q_max(unlimited[0]) > 2 * 23.5 * LPM
    assert b.reference.protocol == "section_4_2" and b.reference.run == "pseudo_inverse"


def test_quick_variants_shorten_time_but_keep_everything_else() -> None:
    full = {p.name: p for p in load_protocols()}
    quick = {p.base_name: p for p in load_protocols(quick=True)}
    assert set(full) == set(quick)
    for name, q in quick.items():
        f = full[name]
        assert q.name == name + "_quick" and q.is_quick
        assert q.sim_end < f.sim_end / 4
        assert q.q_max == f.q_max and q.q_f == f.q_f and q.runs == f.runs
        assert q.reference.protocol == f.reference.protocol + "_quick"
        assert q.algorithm_start <= q.analysis_window[0] < q.analysis_window[1] <= q.sim_end
        assert q.algorithm_start <= q.path_window[0] < q.path_window[1] <= q.algorithm_end
        assert q.path_window[1] - q.path_window[0] >= 2.0  # enough of a lap to compare paths


def test_references_are_ordered_first_and_brought_along_when_not_asked_for() -> None:
    names = [p.name for p in load_protocols()]
    assert names.index("section_4_2") < names.index("section_4_3")
    only = load_protocols([str(SHIPPED / "section_4_3.yaml")])
    assert [p.name for p in only] == ["section_4_2", "section_4_3"]
    assert [r.name for r in only[0].runs] == ["pseudo_inverse"]


def _write(tmp_path: Path, text: str) -> Path:
    src = (SHIPPED / "section_4_3.yaml").read_text()
    path = tmp_path / "p.yaml"
    path.write_text(text if "schema_version" in text else src.replace(*text.split("=>")))
    return path


@pytest.mark.parametrize("edit, key", [
    ("q_max_lpm: 17.0=>q_max_lpm: -3", "protocol.q_max_lpm"),
    ("q_f_lpm: 15.0=>q_f_lpm: 30.0", "protocol.q_f_lpm"),
    ("algorithm_end_s: 40.0=>algorithm_end_s: 5.0", "protocol.algorithm_end_s"),
    ("start_joints_deg: [0, -30, 0, 60, 0, 0, 0]=>start_joints_deg: [0, 1]",
     "protocol.start_joints_deg"),
    ("{name: anti_saturation, method=>{name: pseudo_inverse, method", "protocol.runs"),
    ("radius_m: 0.4=>radius_m: zero", "protocol.circle.radius_m"),
    ("analysis_window_s: [10.0, 40.0]=>analysis_window_s: [40.0, 10.0]",
     "protocol.analysis_window_s"),
    ("path_window_s: [15.0, 39.5]=>path_window_s: [5.0, 39.5]", "protocol.path_window_s"),
    ("motion_filter_s: 0.3=>motion_filter_s: 0", "protocol.motion_filter_s"),
    ("metric: mean_system_flow=>metric: avg_system_flow_lpm", "protocol.claims[6].metric"),
])
def test_bad_protocol_files_name_the_key(tmp_path: Path, edit: str, key: str) -> None:
    path = _write(tmp_path, edit)
    with pytest.raises(ConfigError) as info:
        load_protocol(path)
    assert info.value.key == key
    assert str(path) in str(info.value)


def test_a_reference_to_a_missing_run_is_an_error(tmp_path: Path) -> None:
    path = _write(tmp_path, "reference: {protocol: section_4_2, run: pseudo_inverse}=>"
                            "reference: {protocol: section_4_2, run: nope}")
    with pytest.raises(ConfigError, match="reference.run"):
        load_protocols([str(SHIPPED / "section_4_2.yaml"), str(path)])
