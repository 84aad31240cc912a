"""The seeded lossy network of fake_target: each fault at its configured rate, reproducibly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hydroarm_control.bridge import ImpairedSender, ImpairmentConfig


def _run(cfg: ImpairmentConfig, n: int = 4000, period: float = 0.01, seed: int = 0):
    out: list[tuple[float, bytes, int]] = []
    now = [0.0]
    ch = ImpairedSender(lambda data, meta: out.append((now[0], data, meta)), cfg,
                        np.random.default_rng(seed))
    for k in range(n):
        now[0] = k * period
        ch.flush(now[0])
        ch.submit(k.to_bytes(4, "little") * 8, now[0], k)
    for k in range(n, n + 1000):  # drain everything scheduled
        now[0] = k * period
        ch.flush(now[0])
    return out, ch


def _binomial_ok(count: int, n: int, p: float) -> bool:
    """Within 5 standard deviations of n p (fails for a wrong rate, not by chance)."""
    return abs(count - n * p) <= 5 * math.sqrt(n * p * (1 - p)) + 1


def test_no_faults_delivers_everything_at_once_in_order() -> None:
    out, ch = _run(ImpairmentConfig())
    assert [m for _t, _d, m in out] == list(range(4000))
    assert all(t == m * 0.01 for t, _d, m in out)


@pytest.mark.parametrize("p", [0.05, 0.3])
def test_drop_loses_the_configured_fraction(p: float) -> None:
    out, ch = _run(ImpairmentConfig(drop=p))
    assert _binomial_ok(4000 - len(out), 4000, p)
    assert ch.counts.dropped == 4000 - len(out)


def test_duplicate_sends_the_configured_fraction_twice() -> None:
    out, ch = _run(ImpairmentConfig(duplicate=0.1))
    metas = [m for _t, _d, m in out]
    dups = len(metas) - len(set(metas))
    assert _binomial_ok(dups, 4000, 0.1) and dups == ch.counts.duplicated


def test_corrupt_changes_exactly_one_byte_of_the_configured_fraction() -> None:
    out, ch = _run(ImpairmentConfig(corrupt=0.2))
    changed = 0
    for _t, data, k in out:
        original = k.to_bytes(4, "little") * 8
        diff = sum(a != b for a, b in zip(data, original, strict=True))
        assert diff in (0, 1) and len(data) == len(original)
        changed += diff
    assert _binomial_ok(changed, 4000, 0.2) and changed == ch.counts.corrupted


def test_delay_and_jitter_stay_within_their_bounds_and_keep_the_order() -> None:
    out, _ = _run(ImpairmentConfig(delay=0.005, jitter=0.02))
    late = np.array([t - m * 0.01 for t, _d, m in out])
    # released after delay + U(0, jitter), never ahead of the one before (FIFO), delivered at
    # the first flush after release
    assert late.min() >= 0.005 and late.max() <= 0.005 + 0.02 + 0.01
    assert late.mean() > 0.005 + 0.01  # the jitter is there (mean of U(0, 20 ms) is 10 ms)
    assert np.std(late) > 0.003
    metas = [m for _t, _d, m in out]
    assert metas == sorted(metas) and len(metas) == 4000


def test_reorder_swaps_a_datagram_behind_the_next() -> None:
    out, ch = _run(ImpairmentConfig(reorder=0.1))
    metas = [m for _t, _d, m in out]
    assert len(metas) + ch.pending == 4000 and len(set(metas)) == len(metas)  # nothing lost
    # a held datagram goes out right behind the next one: nothing moves by more than one place
    assert all(abs(pos - m) <= 1 for pos, m in enumerate(metas))
    inversions = sum(1 for a, b in zip(metas, metas[1:], strict=False) if b < a)
    assert 0 < inversions <= ch.counts.reordered
    assert _binomial_ok(ch.counts.reordered, 4000, 0.1)


def test_the_same_seed_gives_the_same_faults() -> None:
    cfg = ImpairmentConfig(drop=0.1, duplicate=0.05, reorder=0.05, corrupt=0.05, jitter=0.02)
    a, _ = _run(cfg, seed=7)
    b, _ = _run(cfg, seed=7)
    c, _ = _run(cfg, seed=8)
    assert a == b and a != c
