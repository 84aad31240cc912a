"""The preview method's input in the node graph (issue 17 item 2): target_preview's record,
target_generator's core producing it, and flow_optimizer's core using it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hydroarm_control.chain.optimizer_core import OptimizerCore, OptimizerSettings
from hydroarm_control.chain.stamps import StampPolicy
from hydroarm_control.chain.target_core import TargetCore, TargetSettings
from hydroarm_control.model import ArmModel
from hydroarm_control.planning.planner import CircleTarget, PotentialFieldPlanner
from hydroarm_control.resolution import ResolutionParams
from hydroarm_control.resolution.preview import preview_reach
from hydroarm_msgs_py.convert import ConversionError, EndpointVelocity, JointSample
from hydroarm_msgs_py.preview import TargetPreview

MS = 1_000_000
T = 10 * MS


def _core(arm: ArmModel, method: str) -> OptimizerCore:
    return OptimizerCore(arm, method, ResolutionParams.from_config(arm.config), OptimizerSettings(
        period=0.01, resync_threshold=math.radians(10.0), limit_margin=math.radians(0.5),
        halt_manipulability=1e-4, joint_state_timeout_ns=50 * MS, command_timeout_ns=200 * MS,
        stamps=StampPolicy(500 * MS, 1000 * MS)))


def test_record_round_trip_window_and_rejections() -> None:
    stamps = 1_000 * MS + T * np.arange(50)
    points = np.random.default_rng(3).uniform(-1.0, 1.0, (50, 3))
    rec = TargetPreview.from_msg(TargetPreview(stamps[0], stamps, points).to_msg())
    assert np.array_equal(rec.stamps_ns, stamps) and np.array_equal(rec.points, points)
    assert np.array_equal(rec.window(int(stamps[10]), 5, T), points[10:15])
    half = rec.window(int(stamps[10]) + T // 2, 2, T)  # between two points: linear in time
    assert half == pytest.approx(0.5 * (points[10:12] + points[11:13]))
    assert rec.window(int(stamps[46]), 5, T) is None  # runs past the end
    assert rec.window(int(stamps[0]) - T, 2, T) is None  # starts before it
    bad = points.copy()
    bad[3, 1] = np.nan
    for args, reason in (((stamps, bad), "non_finite"), ((stamps[::-1], points), "bad_value"),
                         ((stamps[:10], points), "wrong_length")):
        with pytest.raises(ConversionError) as err:
            TargetPreview(0, *args)
        assert err.value.reason == reason


def test_target_core_preview_is_what_it_will_publish() -> None:
    circle = CircleTarget((0.0, 1.4, 1.4), 0.3, 1.27)
    core = TargetCore(TargetSettings(circle, 1_000 * MS, 2_000 * MS))
    ahead = core.preview(1_500 * MS, 300 * MS, T)
    assert ahead is not None and ahead.stamps_ns.shape == (31,)
    for stamp, point in zip(ahead.stamps_ns.tolist(), ahead.points, strict=True):
        target = core.on_tick(stamp)
        assert target is not None and np.array_equal(target.position, point)
    end = core.preview(2_900 * MS, 300 * MS, T)  # the window ends at 3 s
    assert end is not None and end.stamps_ns[-1] == 3_000 * MS
    assert core.preview(3_100 * MS, 300 * MS, T) is None
    early = core.preview(995 * MS, 50 * MS, T)  # nothing before the start
    assert early is not None and early.stamps_ns[0] == 1_005 * MS


def _circle_through_core(arm: ArmModel, method: str, with_preview: bool, steps: int
                         ) -> tuple[np.ndarray, OptimizerCore]:
    """The core in a kinematic loop (the arm follows the setpoint exactly), fed by eq 36/37 and,
    `with_preview`, by target_generator's target_preview (reach: the method's + 5 steps)."""
    cfg = arm.config
    target = TargetCore(TargetSettings(CircleTarget.from_config(cfg.planner), 0, None))
    planner = PotentialFieldPlanner.from_config(cfg.planner)
    core = _core(arm, method)
    reach = round(preview_reach(arm, 0.01) * 1e9) + 5 * T
    q = np.array(cfg.planner.start_joints)
    flows = np.empty(steps)
    for k in range(steps):
        t = k * T
        point = target.on_tick(t)
        assert point is not None
        if with_preview:
            ahead = target.preview(t, reach, T)
            assert ahead is not None
            core.on_target_preview(TargetPreview.from_msg(ahead.to_msg()))  # over the wire
        xdot = planner.velocity(point.position, arm.tool_position(q))
        assert core.on_joint_state(JointSample(t, arm.joint_names, q, np.zeros(arm.n)),
                                   t) is None
        out = core.on_command(EndpointVelocity(t, xdot), t)
        assert out is not None
        flows[k] = out.estimate.demand_flow_after
        q = np.array(out.setpoint.position)
    return flows, core


def test_flow_optimizer_core_uses_the_preview_and_gains_from_it(arm: ArmModel) -> None:
    """Section 4.2 circle through the optimizer core: with target_preview the preview method
    uses less flow than optimal; without it (ablation) it is optimal step for step."""
    steps = 800
    window = slice(500, 800)
    opt, _ = _circle_through_core(arm, "optimal", False, steps)
    pv, pv_core = _circle_through_core(arm, "preview", True, steps)
    ablated, ab_core = _circle_through_core(arm, "preview", False, steps)
    assert pv_core.counters["preview_missing"] == 0
    assert pv_core.resolver.memory.solves >= steps - 5
    assert float(np.mean(pv[window])) < 0.93 * float(np.mean(opt[window]))
    assert ab_core.counters["preview_missing"] == steps
    assert np.array_equal(ablated, opt)


def test_nodes_wire_target_preview_from_generator_to_optimizer() -> None:
    """target_generator (preview_s > 0) publishes target_preview; flow_optimizer keeps it; with
    preview_s 0 there is no such publisher."""
    from hydroarm_control.nodes.flow_optimizer import FlowOptimizerNode
    from hydroarm_control.nodes.target_generator import TargetGeneratorNode
    from test.nodes.harness import ros_session

    with ros_session() as ros:
        opt = ros.add(FlowOptimizerNode(**ros.kwargs(method="preview")))
        gen = ros.add(TargetGeneratorNode(**ros.kwargs(preview_s=0.5)))
        probe = ros.probe()
        probe.wait_until(lambda: opt.core._target_preview is not None, 10.0, "a target_preview")
        held = opt.core._target_preview
        assert held is not None and held.stamps_ns.shape[0] >= 40
        dt_ns = round(1e9 / gen.get_parameter("rate_hz").value)
        assert np.all(np.diff(held.stamps_ns) == dt_ns)
        quiet = ros.add(TargetGeneratorNode(**ros.kwargs(preview_s=0.0), namespace="/quiet"))
        assert quiet.preview_pub is None


def test_the_inprocess_runner_feeds_the_preview() -> None:
    """The experiments' in-process composed chain hands target_preview to the optimizer core:
    no step of a preview run goes without one once the target runs, and it spends less flow
    than optimal on the same plant (2 s from t = 0, the second second)."""
    from hydroarm_control.experiments.inprocess import InProcessRun, run_inprocess

    runs = {m: run_inprocess(InProcessRun(duration_s=2.0, method=m, target_start_s=0.0))
            for m in ("optimal", "preview")}
    pv = runs["preview"]
    assert pv.counters["flow_optimizer"]["preview_missing"] == 0
    assert pv.counters["flow_optimizer"]["steps"] >= 190
    late = slice(100, 200)
    # measured: 6.80 against 7.64 L/min
    assert float(np.mean(pv.demand_flow_after[late])) < \
        0.95 * float(np.mean(runs["optimal"].demand_flow_after[late]))
