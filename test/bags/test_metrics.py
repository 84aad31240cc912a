"""The metric functions against closed-form answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hydroarm_control.bags import metrics as m

LPM = 1e-3 / 60


def test_energy_of_constant_flow_and_pressure_is_p_q_t():
    # Eq 38: 10 L/min at 12 MPa for 30 s = 12e6 * 10/60000 * 30 = 60 kJ.
    t = np.linspace(0, 30, 3001)
    assert m.energy(t, np.full_like(t, 12e6), np.full_like(t, 10 * LPM)) == pytest.approx(60e3)


def test_time_average_weights_uneven_samples_by_time():
    # y = 1 for 9 s then 3 for 1 s (with a dense tail): the time average is 1.2, not the mean.
    t = np.concatenate([[0.0, 9.0 - 1e-9], np.linspace(9.0, 10.0, 101)])
    y = np.concatenate([[1.0, 1.0], np.full(101, 3.0)])
    assert m.time_average(t, y) == pytest.approx(1.2, rel=1e-6)
    assert np.mean(y) > 2.9
    t2 = np.linspace(0, 2, 201)
    assert m.time_average(t2, t2**2) == pytest.approx(4 / 3, rel=1e-4)  # mean of t^2 on [0, 2]


def test_time_true_counts_held_samples():
    t = np.arange(0, 10, 0.01)
    flag = (t >= 2 - 1e-9) & (t < 5 - 1e-9)
    assert m.time_true(t, flag) == pytest.approx(3.0)


def test_average_speed_of_a_uniform_circle_is_r_omega():
    t = np.linspace(0, 5, 501)
    r, w = 0.4, 1.27
    p = np.stack([np.zeros_like(t), r * np.cos(w * t), r * np.sin(w * t)], axis=1)
    # Chords: 2 r sin(w dt / 2) / dt, within 1e-5 of r w.
    assert m.average_speed(t, p) == pytest.approx(r * w, rel=1e-5)


def test_mean_filter_keeps_constants_and_averages_neighbours():
    np.testing.assert_allclose(m.mean_filter(np.full(50, 2.5), 7), 2.5)
    y = np.array([0.0, 0, 0, 9, 0, 0, 0])
    np.testing.assert_allclose(m.mean_filter(y, 3), [0, 0, 3, 3, 3, 0, 0])
    v = np.tile([1.0, -2.0], (20, 1))
    np.testing.assert_allclose(m.mean_filter(v, 5), v)


def test_distance_to_a_circle_path_is_the_radial_offset():
    rng = np.random.default_rng(0)
    th = np.linspace(0, 2 * np.pi, 400)
    circle = np.stack([np.cos(th), np.sin(th)], axis=1) * 0.4
    ang = rng.uniform(0, 2 * np.pi, 300)
    offset = rng.uniform(-0.1, 0.1, 300)
    pts = np.stack([np.cos(ang), np.sin(ang)], axis=1) * (0.4 + offset)[:, None]
    dist, tangent = m.nearest_on_path(pts, circle)
    # A 400-gon lies inside the circle by at most r (1 - cos(pi/399)) = 12 um.
    np.testing.assert_allclose(dist, np.abs(offset), atol=2e-5)
    # The tangent there is perpendicular to the radius, pointing counter-clockwise.
    radial = pts / np.linalg.norm(pts, axis=1)[:, None]
    np.testing.assert_allclose(np.einsum("ij,ij->i", tangent, radial), 0.0, atol=1e-2)
    assert np.all(radial[:, 0] * tangent[:, 1] - radial[:, 1] * tangent[:, 0] > 0.99)


def test_distance_to_a_sparse_polyline_is_exact():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    pts = np.array([[0.5, 0.2], [1.3, 0.5], [-0.2, 0.0], [2.0, 2.0], [0.9, 0.5]])
    dist, tangent = m.nearest_on_path(pts, path)
    np.testing.assert_allclose(dist, [0.2, 0.3, 0.2, math.hypot(1, 1), 0.1])
    # On a straight polyline the tangent is its direction everywhere.
    _, tangent = m.nearest_on_path(pts, np.array([[0.0, 0.0], [0.4, 0.0], [2.0, 0.0]]))
    np.testing.assert_allclose(tangent, np.tile([1.0, 0.0], (len(pts), 1)), atol=1e-12)


def test_direction_error_is_the_angle_to_the_tangent():
    ang = np.radians([0.0, 10.0, 90.0, 180.0, 45.0])
    v = np.stack([np.cos(ang), np.sin(ang)], axis=1) * 0.3
    v[4] *= 1e-4  # too slow for a direction
    err = m.direction_errors(v, np.tile([1.0, 0.0], (5, 1)), min_speed=0.01)
    np.testing.assert_allclose(np.degrees(err[:4]), [0, 10, 90, 180], atol=1e-9)
    assert np.isnan(err[4])


def test_percentages_shares_and_speed_won_back_as_the_paper_and_issue_7_define_them():
    # Section 4.2's flows 15.687 -> 14.197 L/min are -9.50 %; its energies 94.490 -> 85.182 kJ
    # are the -9.85 % the abstract quotes.
    assert m.percent_change(14.197, 15.687) == pytest.approx(-9.498, abs=1e-3)
    assert m.percent_change(85.182, 94.490) == pytest.approx(-9.851, abs=1e-3)
    # the paper's +7.52 %
    assert m.percent_change(287.60, 267.48) == pytest.approx(7.522, abs=1e-3)
    assert m.percent_change(1.0, 0.0) is None and m.percent_change(None, 1.0) is None
    assert m.share_of_reduction(12.0, 10.0, 8.0) == pytest.approx(50.0)
    assert m.share_of_reduction(12.0, 10.0, 12.0) is None
    assert m.speed_won_back(287.60, 267.48, 308.05) == pytest.approx(49.59, abs=0.01)
    assert m.speed_won_back(1.0, 2.0, 2.0) is None
