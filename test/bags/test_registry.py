"""The metric registry (`bags/registry.py`, `bags.analysis.METRICS`): one SI value per figure,
shown in its display unit.

The values are checked against computations written out here from the raw messages of a
reference bag (read with rosbags' AnyReader, not hydroarm's reader), the unit factors against
literal definitions, and eq 38's energy against the plant's own running energy counter.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from hydroarm_control.bags.analysis import METRICS, analysis_of, run_context
from hydroarm_control.bags.errors import BagError
from hydroarm_control.bags.registry import (
    L_PER_MIN,
    Metric,
    Registry,
    UnknownMetricError,
)
from hydroarm_control.bags.schemas import typestore

REFERENCE = Path(__file__).resolve().parents[2] / "bags" / "reference"
RUN, AGAINST = "sat_anti_saturation", "nosat_pseudo_inverse"
# One display unit in SI, written out from the definitions (not from the code's constants).
SI_PER_DISPLAY = {"L/min": 1e-3 / 60.0, "kJ": 1000.0, "mm": 1e-3, "mm/s": 1e-3, "ms": 1e-3,
                  "deg": math.pi / 180.0, "%": 0.01, "s": 1.0, "W": 1.0, "": 1.0}


def raw(bag: str, topic: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Header stamps [s] and the DiagnosticArray key/values of `topic`, decoded by rosbags."""
    t, cols = [], {}
    with AnyReader([REFERENCE / bag], default_typestore=typestore()) as r:
        conns = [c for c in r.connections if c.topic == topic]
        for c, _, data in r.messages(connections=conns):
            msg = r.deserialize(data, c.msgtype)
            t.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
            for kv in msg.status[0].values:
                cols.setdefault(kv.key, []).append(kv.value)
    out = {}
    for k, v in cols.items():
        try:
            out[k] = np.array([float(x) for x in v])
        except ValueError:
            out[k] = np.array([x.strip().lower() in ("true", "1") for x in v])
    return np.array(t), out


@pytest.fixture(scope="module")
def run(arm):  # type: ignore[no-untyped-def]
    ctx = run_context(REFERENCE / RUN, REFERENCE / AGAINST, model=arm, lower_bound=False)
    return ctx, analysis_of(ctx)


def _window(t: np.ndarray, ctx) -> np.ndarray:  # type: ignore[no-untyped-def]
    lo, hi = ctx.window.start, ctx.window.end
    return (t >= lo - 1e-9) & (t <= hi + 1e-9)


def _mean(t: np.ndarray, y: np.ndarray) -> float:
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)) / (t[-1] - t[0]))


def test_system_flow_and_eq_38_energy_from_the_raw_pump_samples(run) -> None:
    ctx, a = run
    assert (ctx.window.start, ctx.window.end) == (2.0, 12.0)  # the bag's own window
    t, hps = raw(RUN, "/hydroarm/hps_state")
    sel = _window(t, ctx)
    t, q, p_set = t[sel], hps["pump_flow"][sel], hps["pressure_setpoint"][sel]
    assert a["mean_system_flow"] == pytest.approx(_mean(t, q), rel=1e-12)
    assert a["peak_system_flow"] == float(np.max(q))
    e = float(np.sum(0.5 * (p_set[1:] * q[1:] + p_set[:-1] * q[:-1]) * np.diff(t)))
    assert a["energy"] == pytest.approx(e, rel=1e-12)  # eq 38 at the 12 MPa setting [J]
    assert a["mean_power"] == pytest.approx(e / (t[-1] - t[0]), rel=1e-12)
    assert a["duration"] == pytest.approx(10.0, abs=1e-9)


def test_demand_saturation_and_compute_time_from_the_raw_flow_estimate(run) -> None:
    ctx, a = run
    t, fe = raw(RUN, "/hydroarm/flow_estimate")
    sel = _window(t, ctx)
    t = t[sel]
    after, before = fe["demand_flow_after"][sel], fe["demand_flow_before"][sel]
    assert a["mean_demand_flow"] == pytest.approx(_mean(t, after), rel=1e-12)
    assert a["peak_demand_flow"] == float(np.max(after))
    assert a["mean_demand_before"] == pytest.approx(_mean(t, before), rel=1e-12)
    assert a["peak_demand_before"] == float(np.max(before))
    # Each saturated sample holds until the next one (the last for one 10 ms step).
    held = np.append(np.diff(t), 0.01)
    assert a["saturated_time"] == pytest.approx(float(np.sum(held[fe["saturated"][sel]])),
                                                rel=1e-9)
    assert a["saturated_time"] > 1.0  # the run does saturate: the check has something to count
    ct = fe["compute_time"][sel]
    assert a["mean_compute_time"] == pytest.approx(float(np.mean(ct)), rel=1e-12)
    assert a["p99_compute_time"] == pytest.approx(float(np.percentile(ct, 99)), rel=1e-12)


def test_eq_38_energy_is_conserved_against_the_plants_own_counter(run) -> None:
    """The plant integrates p_supply * Q_pump inside every step (its `energy` field); the
    analysis integrates the recorded samples. The two must agree: energy delivered by the pump
    over the window is the same however it is summed."""
    ctx, a = run
    t, hps = raw(RUN, "/hydroarm/hps_state")
    sel = _window(t, ctx)
    delivered = float(hps["energy"][sel][-1] - hps["energy"][sel][0])  # [J]
    assert a["energy_measured"] == pytest.approx(delivered, rel=1e-4)
    # The pressure setting is not the outlet pressure while saturated: eq 38 as the paper
    # evaluates it (at 12 MPa) is visibly different, so the check above can tell them apart.
    assert abs(a["energy"] / delivered - 1.0) > 1e-3


def test_every_display_value_is_its_si_value_in_the_display_unit(run) -> None:
    _, a = run
    shown = 0
    for m in METRICS:
        if m.compute is None or a[m.key] is None:
            continue
        assert m.display_key, m.key
        expected = a[m.key] / SI_PER_DISPLAY[m.display.symbol]
        assert a[m.display_key] == pytest.approx(expected, rel=1e-13), m.key
        assert m.display.to_si(a[m.display_key]) == pytest.approx(a[m.key], rel=1e-15)
        shown += 1
    assert shown >= 17  # every figure the run can give (no bound, no optimum asked for)
    assert a.values["avg_system_flow_lpm"] == a["avg_system_flow_lpm"]
    assert L_PER_MIN.from_si(1e-3 / 60.0) == pytest.approx(1.0, rel=1e-15)


def test_the_registry_has_one_name_per_figure_and_fails_clearly_on_others(run) -> None:
    _, a = run
    names = [k for m in METRICS for k in {m.key, m.display_key} - {""}]  # fallback_steps: one
    assert len(names) == len(set(names))
    assert all(m.key.isidentifier() for m in METRICS)
    with pytest.raises(UnknownMetricError, match="'avg_flow_lpm'.*mean_system_flow"):
        METRICS["avg_flow_lpm"]
    with pytest.raises(BagError):  # a library error like every other
        a["mean_flow"]
    with pytest.raises(KeyError):  # and a KeyError for mapping-style callers
        a["mean_flow"]
    with pytest.raises(ValueError, match="registered twice"):
        Registry((METRICS["duration"], Metric("duration_s", "x", "s", L_PER_MIN)))
    extra = METRICS.extend([Metric("x_flow", "x", "m^3/s", L_PER_MIN)])
    assert "x_flow" in extra and "x_flow" not in METRICS  # extend does not mutate
    assert len(extra) == len(METRICS) + 1
    with pytest.raises(UnknownMetricError, match="SI keys"):
        a.with_si(avg_system_flow_lpm=1.0)


def _documented_keys(text: str) -> set[str]:
    """Backticked names of a markdown text, with `avg/peak_x` expanded to avg_x and peak_x."""
    out = set()
    for token in re.findall(r"`([\w/]+)`", text):
        if "/" not in token:
            out.add(token)
            continue
        left, right = token.split("/", 1)
        prefix, _, alt1 = left.rpartition("_")
        alt2, _, suffix = right.partition("_")
        prefix = prefix + "_" if prefix else ""
        out |= {f"{prefix}{alt1}_{suffix}", f"{prefix}{alt2}_{suffix}"}
    return out


def test_docs_list_every_registered_metric_by_both_keys() -> None:
    docs = (REFERENCE.parents[1] / "docs" / "bags.md").read_text(encoding="utf-8")
    section = docs[docs.index("## The metrics"):docs.index("## Python API")]
    documented = _documented_keys(section)
    missing = [k for m in METRICS for k in (m.key, m.display_key) if k and k not in documented]
    assert missing == []
