"""The held-out paths (experiments/tasks.py) against their geometry written out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hydroarm_control.experiments.tasks import (
    CirclePath,
    LissajousPath,
    PolygonPath,
    WaypointPath,
    load_suite,
)
from hydroarm_control.planning.planner import CircleTarget


def test_the_default_circle_path_is_eq_36() -> None:
    paper = CircleTarget((0.0, 1.4, 1.4), 0.4, 1.27)
    path = CirclePath((0.0, 1.4, 1.4), 0.4, 1.27)
    for t in np.linspace(0.0, 10.0, 37):
        np.testing.assert_allclose(path.point(t), paper.point(t), atol=1e-15)


def test_a_circle_in_another_plane_stays_in_it_at_its_radius() -> None:
    c = np.array([0.1, 1.3, 1.2])
    path = CirclePath(tuple(c), 0.3, 2.0, u=(1, 0, 0), v=(0, 1, 1))
    normal = np.cross([1, 0, 0], np.array([0, 1, 1]) / math.sqrt(2))
    pts = np.array([path.point(t) for t in np.linspace(0, 3.2, 200)])
    np.testing.assert_allclose(np.linalg.norm(pts - c, axis=1), 0.3, atol=1e-12)
    np.testing.assert_allclose((pts - c) @ normal, 0.0, atol=1e-12)
    # speed w R by finite differences
    h = 1e-6
    speed = np.linalg.norm(path.point(1.0 + h) - path.point(1.0 - h)) / (2 * h)
    assert speed == pytest.approx(2.0 * 0.3, rel=1e-6)


def test_the_figure_eight_crosses_its_centre_twice_per_period() -> None:
    path = LissajousPath((0.0, 1.4, 1.3), 0.35, 0.2, 1.0)
    for t in (0.0, math.pi, 2 * math.pi):
        np.testing.assert_allclose(path.point(t), [0.0, 1.4, 1.3], atol=1e-12)
    # the two lobes: above the centre on one side of it, below on the other
    assert path.point(math.pi / 4)[2] > 1.3 and path.point(3 * math.pi / 4)[2] < 1.3
    assert path.point(math.pi / 4)[1] > 1.4 and path.point(5 * math.pi / 4)[1] < 1.4


def test_the_polygon_visits_its_corners_at_constant_speed() -> None:
    corners = ((0.0, 0.0, 0.0), (0.5, 0.0, 0.0), (0.5, 0.3, 0.0))
    path = PolygonPath(corners, 0.25)
    perimeter = 0.5 + 0.3 + math.hypot(0.5, 0.3)
    np.testing.assert_allclose(path.point(0.5 / 0.25), corners[1], atol=1e-12)
    np.testing.assert_allclose(path.point(0.8 / 0.25), corners[2], atol=1e-12)
    np.testing.assert_allclose(path.point(perimeter / 0.25), corners[0], atol=1e-12)
    h = 1e-4
    for t in (0.3, 2.5, 4.0):  # on an edge, away from the corners
        v = np.linalg.norm(path.point(t + h) - path.point(t - h)) / (2 * h)
        assert v == pytest.approx(0.25, rel=1e-6)


def test_waypoints_jump_every_dwell_and_cycle() -> None:
    pts = ((0, 1.5, 1.0), (0.4, 1.45, 1.2))
    path = WaypointPath(pts, 3.0)
    np.testing.assert_allclose(path.point(2.99), pts[0])
    np.testing.assert_allclose(path.point(3.0), pts[1])
    np.testing.assert_allclose(path.point(6.5), pts[0])


def test_the_shipped_suite_has_six_or_more_tasks_none_of_them_the_papers_circle(arm) -> None:
    suite = load_suite()
    assert len(suite.tasks) >= 6
    paper = CircleTarget((0.0, 1.4, 1.4), 0.4, 1.27)
    starts = set()
    for task in suite.tasks:
        ts = np.linspace(0.0, task.duration, 50)
        assert not np.allclose([task.path.point(t) for t in ts], [paper.point(t) for t in ts])
        assert arm.within_limits(task.start_joints)
        starts.add(tuple(np.round(task.start_joints, 6)))
    assert len(starts) >= 3  # several start poses
    kinds = {type(t.path).__name__ for t in suite.tasks}
    assert kinds == {"CirclePath", "LissajousPath", "PolygonPath", "WaypointPath"}
