"""The paper's Section 4 metrics as pure numpy functions (no bags, no ROS).

Time series are sampled signals (t [s], y); averages are time-weighted (trapezoid integral over
the span), so uneven sampling does not bias them. Paths are (N, 2) or (N, 3) arrays [m].
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from hydroarm_base.typing import FloatArray
from hydroarm_control.bags.errors import MetricInputError


def integral(t: FloatArray, y: FloatArray) -> float:
    """Trapezoid integral of y dt over the samples (NaN samples dropped)."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    ok = np.isfinite(y)
    t, y = t[ok], y[ok]
    if len(t) < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def time_average(t: FloatArray, y: FloatArray) -> float:
    """Time-weighted mean of y over its samples; NaN when there is no span."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    ok = np.isfinite(y)
    t, y = t[ok], y[ok]
    if len(t) == 0:
        return math.nan
    if len(t) == 1 or t[-1] <= t[0]:
        return float(np.mean(y))
    return integral(t, y) / float(t[-1] - t[0])


def energy(t: FloatArray, pressure: FloatArray, flow: FloatArray) -> float:
    """Eq 38: E_c = integral of p Q dt [J] (p [Pa], Q [m^3/s])."""
    return integral(t, np.asarray(pressure, float) * np.asarray(flow, float))


def time_true(t: FloatArray, flag: NDArray[np.bool_] | FloatArray) -> float:
    """Time a boolean signal spends true [s]: each sample holds until the next one (the last for
    the median step)."""
    t = np.asarray(t, float)
    flag = np.asarray(flag, bool)
    if len(t) == 0:
        return 0.0
    dt = np.diff(t)
    last = float(np.median(dt)) if len(dt) else 0.0
    return float(np.sum(np.append(dt, last)[flag]))


def path_length(points: FloatArray) -> float:
    p = np.asarray(points, float)
    if len(p) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def average_speed(t: FloatArray, points: FloatArray) -> float:
    """Average endpoint speed [m/s]: path length over elapsed time (Section 4.3's 308 mm/s)."""
    t = np.asarray(t, float)
    if len(t) < 2 or t[-1] <= t[0]:
        return math.nan
    return path_length(points) / float(t[-1] - t[0])


def velocities(t: FloatArray, points: FloatArray) -> FloatArray:
    """Endpoint velocity by central differences (one-sided at the ends) [m/s]."""
    p = np.asarray(points, float)
    if len(p) < 2:
        return np.zeros_like(p)
    return np.gradient(p, np.asarray(t, float), axis=0)


def mean_filter(y: FloatArray, n: int) -> FloatArray:
    """Centred moving average over n samples along axis 0 (Figure 13's "mean filtering").

    The window shrinks at the ends, so a constant signal stays exactly constant.
    """
    y = np.asarray(y, float)
    if n <= 1 or len(y) == 0:
        return y.copy()
    n = min(n, len(y))
    half = n // 2
    kernel = np.ones(n)

    def centred(x: FloatArray) -> FloatArray:
        return np.convolve(x, kernel, mode="full")[half:half + len(y)]

    count = centred(np.ones(len(y)))
    if y.ndim == 1:
        return centred(y) / count
    return np.stack([centred(y[:, j]) for j in range(y.shape[1])], axis=1) / count[:, None]


def samples_for(duration: float, t: FloatArray) -> int:
    """How many samples span `duration` [s] at the median step of t."""
    t = np.asarray(t, float)
    if duration <= 0 or len(t) < 2:
        return 1
    dt = float(np.median(np.diff(t)))
    return max(1, int(round(duration / dt))) if dt > 0 else 1


def densify(path: FloatArray, spacing: float) -> tuple[FloatArray, NDArray[np.int64]]:
    """Extra vertices along each segment so none is longer than `spacing`; returns the points
    and, for each, the index of the original segment it lies on."""
    p = np.asarray(path, float)
    if len(p) < 2:
        return p.copy(), np.zeros(len(p), np.int64)
    seg = np.diff(p, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    pieces = np.maximum(1, np.ceil(lengths / spacing).astype(np.int64))
    seg_idx = np.repeat(np.arange(len(seg)), pieces)
    starts = np.cumsum(pieces) - pieces
    frac = (np.arange(pieces.sum()) - np.repeat(starts, pieces)) / np.repeat(pieces, pieces)
    pts = p[seg_idx] + seg[seg_idx] * frac[:, None]
    return np.vstack([pts, p[-1:]]), np.append(seg_idx, len(seg) - 1)


def nearest_on_path(points: FloatArray, path: FloatArray, *, spacing: float | None = None,
                    candidates: int = 4, tangent_path: FloatArray | None = None
                    ) -> tuple[FloatArray, FloatArray]:
    """Distance from each point to the polyline `path`, and the unit tangent of the path at the
    nearest point (oriented in the path's direction of travel).

    The tangent is interpolated along the segment between the vertex tangents (central
    differences of the vertices), so a sampled curve's tangent is not mistaken for its chord:
    for a circle sampled every 0.0127 rad the chord alone would be off by 0.36 degrees.
    `tangent_path` (same length as `path`, e.g. a mean-filtered copy) supplies the vertex tangents
    instead, so a ripple can be smoothed out of the directions without shrinking the distances.

    Exact point-to-segment distances on the segments next to the `candidates` nearest vertices of
    a densified copy of the path (vertex spacing `spacing`, default path length / 20000 but at
    least 0.5 mm), so the error is at most a fraction of the spacing.
    """
    pts = np.asarray(points, float)
    ref = np.asarray(path, float)
    if len(ref) < 2:
        raise MetricInputError("a reference path needs at least two points")
    tref = ref if tangent_path is None else np.asarray(tangent_path, float)
    if tref.shape != ref.shape:
        raise MetricInputError("tangent_path must have the shape of path")
    # Drop repeated vertices (a resting arm) so every segment has a direction.
    keep = np.append(True, np.linalg.norm(np.diff(ref, axis=0), axis=1) > 1e-12)
    ref, tref = ref[keep], tref[keep]
    if len(ref) < 2:
        raise MetricInputError("the reference path does not move")
    if spacing is None:
        spacing = max(5e-4, path_length(ref) / 20000)
    dense, seg_of = densify(ref, spacing)
    tree = cKDTree(dense)
    k = min(candidates, len(dense))
    _, idx = tree.query(pts, k=k)
    idx = np.asarray(idx).reshape(len(pts), k)
    a_all, b_all = ref[:-1], ref[1:]
    d_all = b_all - a_all
    len2 = np.einsum("ij,ij->i", d_all, d_all)
    best = np.full(len(pts), np.inf)
    best_seg = np.zeros(len(pts), np.int64)
    best_u = np.zeros(len(pts))
    n_seg = len(a_all)
    for j in range(k):
        s0 = seg_of[idx[:, j]]
        for s in (s0 - 1, s0, s0 + 1):
            s = np.clip(s, 0, n_seg - 1)
            a, d = a_all[s], d_all[s]
            u = np.clip(np.einsum("ij,ij->i", pts - a, d) / len2[s], 0.0, 1.0)
            dist = np.linalg.norm(pts - (a + d * u[:, None]), axis=1)
            better = dist < best
            best[better] = dist[better]
            best_seg[better] = s[better]
            best_u[better] = u[better]
    vertex_t = np.gradient(tref, axis=0, edge_order=2 if len(ref) > 2 else 1)
    # Second-order ends suit an evenly sampled curve; where they point against the end chord
    # (uneven spacing) use the chord.
    for end, chord_end in ((0, d_all[0]), (-1, d_all[-1])):
        if vertex_t[end] @ chord_end <= 0:
            vertex_t[end] = chord_end
    vnorm = np.linalg.norm(vertex_t, axis=1)
    vertex_t = np.where((vnorm > 1e-15)[:, None], vertex_t, np.vstack([d_all, d_all[-1:]]))
    vertex_t /= np.linalg.norm(vertex_t, axis=1)[:, None]
    tangents = ((1.0 - best_u)[:, None] * vertex_t[best_seg]
                + best_u[:, None] * vertex_t[best_seg + 1])
    norm = np.linalg.norm(tangents, axis=1)
    chord = d_all[best_seg] / np.sqrt(len2[best_seg])[:, None]
    # Where the vertex tangents cancel (a path reversing on itself) fall back to the chord.
    tangents = np.where((norm > 1e-9)[:, None], tangents / np.maximum(norm, 1e-12)[:, None], chord)
    return best, tangents


def direction_errors(velocity: FloatArray, tangents: FloatArray, min_speed: float) -> FloatArray:
    """Angle between each velocity and the reference tangent [rad]; NaN below `min_speed`."""
    v = np.asarray(velocity, float)
    speed = np.linalg.norm(v, axis=1)
    cos = np.einsum("ij,ij->i", v, tangents) / np.where(speed > 0, speed, 1.0)
    ang = np.arccos(np.clip(cos, -1.0, 1.0))
    return np.where(speed >= min_speed, ang, np.nan)


def percent_change(new: float | None, old: float | None) -> float | None:
    """(new - old) / |old| * 100, the way the paper reports differences; None if undefined."""
    if new is None or old is None or not math.isfinite(new) or not math.isfinite(old) or old == 0:
        return None
    return (new - old) / abs(old) * 100.0


def fraction_of_reduction(reference: float | None, achieved: float | None,
                          bound: float | None) -> float | None:
    """Issue 7: share of the possible reduction (reference -> bound) captured, as a fraction:
    (reference - achieved) / (reference - bound); None when no reduction is possible."""
    if reference is None or achieved is None or bound is None:
        return None
    possible = reference - bound
    if not math.isfinite(possible) or possible <= 0:
        return None
    return (reference - achieved) / possible


def share_of_reduction(reference: float | None, achieved: float | None,
                       bound: float | None) -> float | None:
    """`fraction_of_reduction` in % (the same floating-point result times 100)."""
    share = fraction_of_reduction(reference, achieved, bound)
    return None if share is None else share * 100.0


def speed_won_back(v_method: float | None, v_anti_saturation: float | None,
                   v_unsaturated: float | None) -> float | None:
    """Issue 7: (v_method - v_as) / (v_unsat - v_as) [%] of the speed lost to saturation."""
    if v_method is None or v_anti_saturation is None or v_unsaturated is None:
        return None
    lost = v_unsaturated - v_anti_saturation
    if not math.isfinite(lost) or lost <= 0:
        return None
    return (v_method - v_anti_saturation) / lost * 100.0
