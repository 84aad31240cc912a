"""Sim-time stamps: a zero stamp is step 0, not "unset"; repeated step-0 copies collapse."""

import numpy as np

from hydroarm_control.bags.reader import _last_per_stamp, _stamp_or_log


def test_a_zero_stamp_is_kept_when_the_topic_carries_stamps() -> None:
    stamps = np.array([0, 0, 10_000_000, 20_000_000], np.int64)
    logs = [5, 6, 7, 8]
    np.testing.assert_array_equal(_stamp_or_log(stamps, logs), stamps)


def test_a_topic_without_stamps_falls_back_to_log_time() -> None:
    stamps = np.zeros(3, np.int64)
    np.testing.assert_array_equal(_stamp_or_log(stamps, [5, 6, 7]), [5, 6, 7])


def test_repeated_copies_of_one_stamp_keep_only_the_last() -> None:
    t = np.array([0, 0, 0, 10, 20, 20, 30], np.int64)
    idx = _last_per_stamp(t)
    np.testing.assert_array_equal(idx, [2, 3, 5, 6])
    assert np.all(np.diff(t[idx]) > 0)
