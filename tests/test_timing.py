"""Bounded call-time bookkeeping: a long run keeps a fixed window and exact running figures."""

import numpy as np
import pytest

from mpc_expert.timing import CallTimes, ControllerTiming


def test_call_times_keep_a_fixed_window_and_exact_totals():
    times = CallTimes(window=100)
    values = np.linspace(1e-4, 2e-3, 10_000)
    for v in values:
        times.add(float(v))
    assert len(times) == 10_000 and times.recent().size == 100
    assert times.total_s == pytest.approx(values.sum()) and times.max_s == pytest.approx(values.max())
    assert times.median_ms() == pytest.approx(np.median(values[-100:]) * 1e3)
    times.reset()
    assert len(times) == 0 and np.isnan(times.median_ms())
    with pytest.raises(ValueError, match="window"):
        CallTimes(window=0)


def test_controller_timing_reports_both_parts():
    timing = ControllerTiming(window=8)
    timing.mpc.add(0.003)
    timing.wbc.add(0.0005)
    timing.wbc.add(0.0007)
    stats = timing.stats()
    assert stats["mpc_calls"] == 1 and stats["wbc_calls"] == 2
    assert stats["wbc_median_ms"] == pytest.approx(0.6) and stats["wbc_max_ms"] == pytest.approx(0.7)
    timing.reset()
    assert timing.stats()["mpc_calls"] == 0
