"""The experiments' registry (`experiments/metrics.EXPERIMENT_METRICS`) and the `RunMetrics` it
fills, on a reference bag: SI values straight from the registry, volume and energy conserved
between figures computed by different functions, and the paper's figures in the units the
registry shows them in."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from hydroarm_control.bags.analysis import load_run
from hydroarm_control.experiments.analysis import run_metrics
from hydroarm_control.experiments.metrics import EXPERIMENT_METRICS, RunMetrics
from hydroarm_control.experiments.protocol import load_protocol
from hydroarm_control.experiments.reference import PAPER_FIGURES

REFERENCE = Path(__file__).resolve().parents[2] / "bags" / "reference"


@pytest.fixture(scope="module")
def asfo(arm):  # type: ignore[no-untyped-def]
    """section_4_3's anti_saturation run on its reference bag, against the 4.2 pseudo-inverse."""
    data = load_run(REFERENCE / "sat_anti_saturation", arm)
    ref = load_run(REFERENCE / "nosat_pseudo_inverse", arm)
    w = tuple(data.run_info["window"])
    p = dataclasses.replace(load_protocol("section_4_3"), analysis_window=w,
                            path_window=(7.0, w[1] - 0.5))
    m, a = run_metrics(data, ref, p, p.run("anti_saturation"), arm, bound=False)
    return data, m, a


def test_pump_volume_and_energy_are_conserved_across_the_figures(asfo) -> None:
    """V = integral Q dt (cumulative flow) = mean Q * T (average system flow), E_c = p V at the
    constant 12 MPa setting (eq 38), mean power = E_c / T: each figure comes from its own
    function over the same samples, so a mismatch means one of them integrates differently."""
    data, m, _ = asfo
    lo, hi = m.window
    t = data.t_hps[(data.t_hps >= lo - 1e-9) & (data.t_hps <= hi + 1e-9)]
    span = float(t[-1] - t[0])
    assert np.all(data.pressure_setpoint == 12e6)
    assert m.cumulative_flow == pytest.approx(m.mean_system_flow * span, rel=1e-12)
    assert m.energy == pytest.approx(12e6 * m.cumulative_flow, rel=1e-12)
    assert m.mean_power == pytest.approx(m.energy / span, rel=1e-12)
    assert 0.0 < m.mean_system_flow <= m.peak_system_flow <= m.q_max * (1 + 1e-9)


def test_run_metrics_are_the_registrys_si_values_unconverted(asfo) -> None:
    _, m, a = asfo
    for f in dataclasses.fields(RunMetrics):
        value = getattr(m, f.name)
        if f.name not in EXPERIMENT_METRICS or not isinstance(value, float):
            continue
        si = a[f.name]
        if si is None or not math.isfinite(si):
            assert not math.isfinite(value), f.name
        else:
            assert value == si, f.name  # the SI value itself: no display round trip
    assert m.saturated_fraction == a["saturated_time"] / a["duration"]
    assert m.mean_joint_speeds == tuple(a[f"mean_joint{j}_speed"] for j in range(1, 8))


def test_every_reported_float_figure_has_a_registered_unit() -> None:
    """The report shows RunMetrics fields through the registry; each needs an entry."""
    settings = {"q_max", "q_f"}  # the protocol's, not measured
    floats = [f.name for f in dataclasses.fields(RunMetrics)
              if f.type in ("float", float) and f.name not in settings]
    assert len(floats) >= 25
    assert [k for k in floats if k not in EXPERIMENT_METRICS] == []


def test_the_papers_figures_are_in_the_units_the_registry_shows() -> None:
    """reference.py states each figure in the paper's unit; the report converts it with the
    registry's display unit, so the two must name the same unit."""
    for f in PAPER_FIGURES:
        assert EXPERIMENT_METRICS[f.metric].display.symbol == f.unit, (f.metric, f.unit)
