"""config/hydroarm.yaml validation: every bad value stops start-up naming key, value, expected."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import pytest
import yaml

from hydroarm_control.model import ConfigError, default_config_path, load_config

SHIPPED = yaml.safe_load(default_config_path().read_text(encoding="utf-8"))


def write(tmp_path: Path, data: object) -> Path:
    path = tmp_path / "hydroarm.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def edited(path: list[object], value: object) -> dict:
    """A deep copy of the shipped YAML with the key at `path` set to `value`."""
    data = copy.deepcopy(SHIPPED)
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return data


def removed(path: list[object]) -> dict:
    data = copy.deepcopy(SHIPPED)
    node = data
    for key in path[:-1]:
        node = node[key]
    del node[path[-1]]
    return data


def test_an_unchanged_copy_loads_and_converts_to_si(tmp_path) -> None:
    cfg = load_config(write(tmp_path, SHIPPED))
    assert cfg.hydraulics.q_max == pytest.approx(26.5e-3 / 60.0)
    assert cfg.hydraulics.supply_pressure == pytest.approx(12e6)
    assert cfg.joints[0].d == pytest.approx(1.015)
    assert cfg.joints[3].lower == 0.0 and cfg.joints[3].upper == pytest.approx(math.radians(120))
    assert cfg.cylinders[1].area_extend == pytest.approx(31.172e-4)
    assert cfg.cylinders[0].area_extend == pytest.approx(5.52e-6 * 180.0 / math.pi)
    assert cfg.resolution.k <= 0.0


@pytest.mark.parametrize(("path", "key"), [
    (["hydraulics", "q_max_lpm"], "hydraulics.q_max_lpm"),
    (["resolution", "k_m"], "resolution.k_m"),
    (["planner", "k_v"], "planner.k_v"),
    (["arm", "joints", 3, "a_mm"], "arm.joints[3].a_mm"),
    (["cylinders", 1, "phi_deg"], "cylinders[1].phi_deg"),
])
def test_a_missing_key_is_named(tmp_path, path, key) -> None:
    with pytest.raises(ConfigError) as err:
        load_config(write(tmp_path, removed(path)))
    assert err.value.key == key
    assert err.value.value == "<missing>"
    assert key in str(err.value) and "required" in str(err.value)


@pytest.mark.parametrize(("path", "value", "key", "expected"), [
    (["resolution", "k"], "fast", "resolution.k", "a number"),
    (["planner", "control_period_s"], [0.01], "planner.control_period_s", "a number"),
    (["arm", "joints", 1, "limits_deg"], 40, "arm.joints[1].limits_deg", "a list"),
    (["resolution", "method"], 3, "resolution.method", "a non-empty string"),
    (["cylinders", 0, "kind"], "rotary", "cylinders[0].kind", "one of swing, linear"),
])
def test_a_wrong_type_is_named_with_its_value_and_what_was_expected(
        tmp_path, path, value, key, expected) -> None:
    with pytest.raises(ConfigError) as err:
        load_config(write(tmp_path, edited(path, value)))
    assert err.value.key == key
    assert err.value.value == value
    assert expected in err.value.expected
    assert key in str(err.value) and repr(value) in str(err.value)


@pytest.mark.parametrize(("path", "value", "key", "expected"), [
    (["resolution", "k"], 5.0, "resolution.k", "<= 0.0"),  # eq 30: k must descend the flow
    (["resolution", "k_m"], -1.0, "resolution.k_m", ">= 0.0"),
    (["resolution", "near_limit_fraction"], 0.9, "resolution.near_limit_fraction", "<= 0.5"),
    (["planner", "k_v"], 0.0, "planner.k_v", "> 0.0"),
    (["hydraulics", "q_f_lpm"], 30.0, "hydraulics.q_f_lpm", "q_max_lpm"),
    (["cylinders", 1, "area_rod_cm2"], 40.0, "cylinders[1].area_rod_cm2", "less than"),
    (["hydraulics", "supply_pressure_mpa"], float("inf"), "hydraulics.supply_pressure_mpa",
     "finite"),
])
def test_an_out_of_range_value_is_named_with_the_allowed_range(
        tmp_path, path, value, key, expected) -> None:
    with pytest.raises(ConfigError) as err:
        load_config(write(tmp_path, edited(path, value)))
    assert err.value.key == key
    assert expected in err.value.expected
    assert key in str(err.value)


def test_a_missing_or_broken_file_is_a_config_error(tmp_path) -> None:
    with pytest.raises(ConfigError, match="readable"):
        load_config(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("arm: [unclosed\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="valid YAML"):
        load_config(bad)


@pytest.mark.parametrize(("q_f", "q_leak", "q_max", "ok"), [
    (25.0, 0.5, 26.5, True), (26.0, 0.5, 26.5, True), (26.0, 0.6, 26.5, False),
    (15.0, 0.5, 17.0, True), (16.6, 0.5, 17.0, False),
])
def test_the_flow_threshold_check_is_q_f_plus_q_leak_at_most_q_max(
        tmp_path, q_f, q_leak, q_max, ok) -> None:
    """Eq 20's Q_f cannot promise more than the pump gives: Q_f + Q_l <= Q_max (one check for
    the YAML and flow_optimizer's parameters, `flow_threshold_problem`)."""
    from hydroarm_control.model.config import flow_threshold_problem

    problem = flow_threshold_problem(q_f, q_leak, q_max)
    assert (problem is None) == ok
    data = copy.deepcopy(SHIPPED)
    data["hydraulics"].update(q_f_lpm=q_f, q_leak_lpm=q_leak, q_max_lpm=q_max)
    if ok:
        cfg = load_config(write(tmp_path, data))
        assert cfg.hydraulics.q_f + cfg.hydraulics.q_leak <= cfg.hydraulics.q_max * (1 + 1e-15)
        return
    assert f"<= q_max_lpm ({q_max})" in problem
    with pytest.raises(ConfigError) as err:
        load_config(write(tmp_path, data))
    assert err.value.key == "hydraulics.q_f_lpm" and err.value.expected == problem


def test_the_config_circle_is_the_eq_36_target_path(tmp_path) -> None:
    """planner.circle is read into the one circle record, whose point(t) is eq 36 written out."""
    from hydroarm_control.planning.planner import CircleTarget

    data = copy.deepcopy(SHIPPED)
    data["planner"]["circle"].update(center_m=[0.1, 1.2, 1.3], radius_m=0.3, omega_rad_s=0.9)
    cfg = load_config(write(tmp_path, data))
    circle = CircleTarget.from_config(cfg.planner)
    assert isinstance(cfg.planner.circle, CircleTarget) and circle == cfg.planner.circle
    for t in (0.0, 0.7, 3.1, 12.0):
        want = [0.1, 1.2 + 0.3 * math.cos(0.9 * t), 1.3 + 0.3 * math.sin(0.9 * t)]
        assert circle.point(t).tolist() == pytest.approx(want, rel=1e-15, abs=1e-15)
