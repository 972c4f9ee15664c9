"""Bounded per-call timing: the last calls in a ring buffer, and running totals.

A policy collecting data for hours makes millions of calls; keeping every call's time grew the
expert's memory by about 0.9 MB per 30 s simulated. :class:`CallTimes` keeps a fixed window
for the median and counts, totals and the maximum over all calls.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CallTimes", "ControllerTiming"]


class CallTimes:
    """Wall times of a function's calls (s): the last ``window`` in a ring buffer, and the
    count, total and maximum of all."""

    def __init__(self, window: int = 4096) -> None:
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window!r}")
        self._ring = np.zeros(window)
        self.reset()

    def reset(self) -> None:
        self.count = 0
        self.total_s = 0.0
        self.max_s = 0.0

    def add(self, seconds: float) -> None:
        self._ring[self.count % self._ring.size] = seconds
        self.count += 1
        self.total_s += seconds
        self.max_s = max(self.max_s, seconds)

    def recent(self) -> np.ndarray:
        """The times of the last calls the window holds (in ring order, not call order)."""
        return self._ring[:min(self.count, self._ring.size)].copy()

    def median_ms(self) -> float:
        """Median over the window, ms (NaN before the first call)."""
        return float(np.median(self.recent()) * 1e3) if self.count else float("nan")

    def __len__(self) -> int:
        return self.count


class ControllerTiming:
    """The MPC's and the WBC's call times of a controller."""

    def __init__(self, window: int = 4096) -> None:
        self.mpc = CallTimes(window)
        self.wbc = CallTimes(window)

    def reset(self) -> None:
        """Forget every call so far (e.g. after a warm-up that is not to be timed)."""
        self.mpc.reset()
        self.wbc.reset()

    def stats(self) -> dict[str, float | int]:
        return {"mpc_median_ms": self.mpc.median_ms(), "wbc_median_ms": self.wbc.median_ms(),
                "mpc_max_ms": self.mpc.max_s * 1e3, "wbc_max_ms": self.wbc.max_s * 1e3,
                "mpc_calls": self.mpc.count, "wbc_calls": self.wbc.count}
