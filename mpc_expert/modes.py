"""Contact modes, mode schedules and swing profiles (paper Sections 3.2, 3.4, 3.6.4).

**Numbering (OCS2's, adopted here).** A mode is a 4-bit number of contact flags,
``LF * 8 + RF * 4 + LH * 2 + RH``: 15 is all four wheels on the ground, 0 all in the air,
9 = LF and RH in contact (``LF_RH``), 6 = RF and LH (``RF_LH``). The paper's "16 subsystems"
are these 16 numbers; its "16" reads as 1-based stance (our 15).

**Trot.** The paper's trot "alternates subsystems 9 and 16 with a period of 0.8 s". Taken
literally (9 = LF_RH, 16 = stance) only one diagonal pair would ever lift; we read it as the
usual trot, LF_RH (9) <-> RF_LH (6), each phase half the period, and keep the literal
reading as ``ModeSchedule.paper_literal_trot``.

**Swing profile (Eq. 40).** A swinging wheel centre follows a vertical cubic profile: up from
its lift-off height to ``height`` at mid-swing and back down, zero vertical velocity at
lift-off, apex and touch-down (two cubic segments). The MPC tracks its velocity ``v_ref_z``.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field

import numpy as np

__all__ = ["STANCE", "LF_RH", "RF_LH", "contact_flags", "mode_number", "ModeSchedule", "SwingProfile"]

STANCE = 15
LF_RH = 9
RF_LH = 6


def contact_flags(mode: int) -> tuple[bool, bool, bool, bool]:
    """Contact flags (LF, RF, LH, RH) of a mode number 0..15."""
    if not 0 <= int(mode) <= 15:
        raise ValueError(f"mode must be in 0..15, got {mode}")
    m = int(mode)
    return bool(m & 8), bool(m & 4), bool(m & 2), bool(m & 1)


def mode_number(flags) -> int:
    """Inverse of :func:`contact_flags`."""
    lf, rf, lh, rh = (bool(f) for f in flags)
    return lf * 8 + rf * 4 + lh * 2 + rh


@dataclass(frozen=True)
class SwingProfile:
    """Cubic vertical swing profile of Eq. (40): apex ``height_m`` above lift-off at mid-swing."""

    height_m: float = 0.1

    def height(self, phase: float, duration: float) -> float:
        """Height above lift-off at time ``phase`` (s) into a swing of ``duration`` (s)."""
        z, _ = self._eval(phase, duration)
        return z

    def velocity(self, phase: float, duration: float) -> float:
        """Vertical velocity ``v_ref_z`` (m/s) at time ``phase`` into the swing."""
        _, dz = self._eval(phase, duration)
        return dz

    def heights(self, phase: np.ndarray, duration: np.ndarray) -> np.ndarray:
        """:meth:`height` for arrays of phases and durations (0 where ``duration <= 0``)."""
        phase, duration = np.asarray(phase, dtype=float), np.asarray(duration, dtype=float)
        half = np.where(duration > 0, duration / 2, 1.0)
        t = np.clip(phase, 0.0, np.maximum(duration, 0.0))
        tau = np.where(t <= half, t / half, (duration - t) / half)
        return np.where(duration > 0, self.height_m * (3 * tau**2 - 2 * tau**3), 0.0)

    def _eval(self, phase: float, duration: float) -> tuple[float, float]:
        if duration <= 0:
            return 0.0, 0.0
        half = duration / 2
        t = min(max(phase, 0.0), duration)
        tau = t / half if t <= half else (duration - t) / half  # 0 -> 1 -> 0
        sign = 1.0 if t <= half else -1.0
        z = self.height_m * (3 * tau**2 - 2 * tau**3)
        dz = sign * self.height_m * (6 * tau - 6 * tau**2) / half
        return z, dz


@dataclass
class ModeSchedule:
    """Modes over time: ``modes[k]`` holds from ``event_times[k-1]`` to ``event_times[k]``.

    ``len(modes) == len(event_times) + 1``; before the first event ``modes[0]`` holds, after
    the last ``modes[-1]``. Times are absolute (s). Built with :meth:`stance`, :meth:`trot`,
    :meth:`paper_literal_trot` or directly for custom sequences.
    """

    event_times: list[float] = field(default_factory=list)
    modes: list[int] = field(default_factory=lambda: [STANCE])
    swing: SwingProfile = field(default_factory=SwingProfile)

    def __post_init__(self) -> None:
        if len(self.modes) != len(self.event_times) + 1:
            raise ValueError("ModeSchedule needs len(modes) == len(event_times) + 1")
        if any(b <= a for a, b in zip(self.event_times, self.event_times[1:])):
            raise ValueError("ModeSchedule.event_times must be strictly increasing")
        for m in self.modes:
            contact_flags(m)

    @classmethod
    def stance(cls) -> "ModeSchedule":
        """All-stance driving (mode 15) forever."""
        return cls([], [STANCE])

    @classmethod
    def cyclic(cls, modes: list[int], phase_durations: list[float], t0: float = 0.0,
               t_end: float = 60.0, swing: SwingProfile | None = None) -> "ModeSchedule":
        """Repeat ``modes`` with ``phase_durations`` from ``t0`` to ``t_end``, stance around it."""
        times, seq = [t0], [STANCE]
        t, k = t0, 0
        while t < t_end:
            seq.append(modes[k % len(modes)])
            t += phase_durations[k % len(modes)]
            times.append(t)
            k += 1
        seq.append(STANCE)
        return cls(times, seq, swing or SwingProfile())

    @classmethod
    def trot(cls, period: float = 0.8, t0: float = 0.0, t_end: float = 60.0,
             swing_height: float = 0.1) -> "ModeSchedule":
        """Trot: LF_RH (9) <-> RF_LH (6), each for half the ``period`` (see the module docstring)."""
        return cls.cyclic([LF_RH, RF_LH], [period / 2, period / 2], t0, t_end, SwingProfile(swing_height))

    @classmethod
    def paper_literal_trot(cls, period: float = 0.8, t0: float = 0.0, t_end: float = 60.0,
                           swing_height: float = 0.1) -> "ModeSchedule":
        """The paper's wording read literally: LF_RH (9) <-> stance (15)."""
        return cls.cyclic([LF_RH, STANCE], [period / 2, period / 2], t0, t_end, SwingProfile(swing_height))

    def mode_at(self, t: float) -> int:
        """The mode active at time ``t``."""
        return self.modes[bisect.bisect_right(self.event_times, t)]

    def _tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per phase ``k``: contact flags (K x 4), and for a leg in the air the first and last
        phase of its swing (K x 4 each); rebuilt whenever ``modes`` changes. (The MPC asks ~200
        swing heights per call; scanning the modes for each cost 1.4 ms per call.)"""
        key = tuple(self.modes)  # the tables depend on the modes only; 0.6 us, and safe under in-place edits
        if getattr(self, "_table_key", None) != key:
            flags = np.array([contact_flags(m) for m in self.modes], dtype=bool)
            first = np.zeros(flags.shape, dtype=int)
            last = np.zeros(flags.shape, dtype=int)
            for leg in range(4):
                for k in range(len(flags)):
                    first[k, leg] = first[k - 1, leg] if k > 0 and not flags[k - 1, leg] else k
                for k in range(len(flags) - 1, -1, -1):
                    last[k, leg] = last[k + 1, leg] if k < len(flags) - 1 and not flags[k + 1, leg] else k
            self._table = (flags, first, last)
            self._table_key = key
        return self._table

    def swing_phase(self, t: float, leg: int) -> tuple[float, float] | None:
        """For a leg in the air at ``t``: (time since lift-off, swing duration); else None."""
        return self._swing_phase(self._tables(), bisect.bisect_right(self.event_times, t), t, leg)

    def _swing_phase(self, tables, k: int, t: float, leg: int) -> tuple[float, float] | None:
        """:meth:`swing_phase` in phase ``k`` (the index of ``t`` among the events) of the ``tables``."""
        flags, first, last = tables
        if flags[k, leg]:
            return None
        start, end = int(first[k, leg]), int(last[k, leg])
        t_start = self.event_times[start - 1] if start > 0 else t
        t_end = self.event_times[end] if end < len(self.event_times) else t_start + 1.0
        return t - t_start, t_end - t_start

    def swing_velocity(self, t: float, leg: int) -> float:
        """Eq. (40) reference ``v_ref_z`` of ``leg`` at ``t`` (0 in contact)."""
        ph = self.swing_phase(t, leg)
        return 0.0 if ph is None else self.swing.velocity(*ph)

    def swing_height(self, t: float, leg: int) -> float:
        """Planned height of ``leg``'s wheel above its lift-off height at ``t`` (0 in contact)."""
        ph = self.swing_phase(t, leg)
        return 0.0 if ph is None else self.swing.height(*ph)

    def swing_targets(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`swing_height` and :meth:`swing_velocity` of the four legs at ``t`` (4 each), with
        the phase looked up once (the WBC asks every tick)."""
        tables, k = self._tables(), bisect.bisect_right(self.event_times, t)
        heights, velocities = np.zeros(4), np.zeros(4)
        for leg in range(4):
            phase = self._swing_phase(tables, k, t, leg)
            if phase is not None:
                heights[leg], velocities[leg] = self.swing._eval(*phase)
        return heights, velocities

    def flags_at(self, t: float) -> np.ndarray:
        """Contact flags (4 bools) at time ``t``: :meth:`flags_array`'s row, as booleans."""
        return self._tables()[0][bisect.bisect_right(self.event_times, t)].copy()

    def swing_heights(self, times: np.ndarray) -> np.ndarray:
        """:meth:`swing_height` of the four legs at each of ``times``, as a (len(times), 4) array."""
        flags, first, last = self._tables()
        times = np.asarray(times, dtype=float)
        ev = np.asarray(self.event_times, dtype=float)
        k = np.searchsorted(ev, times, side="right")
        start, end = first[k], last[k]  # (T, 4) phase indices
        ev_pad = np.append(ev, 0.0)  # index -1 (start 0) and len(ev) (end in the last phase) are masked below
        tt = np.broadcast_to(times[:, None], start.shape)
        t_start = np.where(start > 0, ev_pad[start - 1], tt)
        t_end = np.where(end < len(ev), ev_pad[end], t_start + 1.0)
        z = self.swing.heights(tt - t_start, t_end - t_start)
        return np.where(flags[k], 0.0, z)

    def flags_array(self, times: np.ndarray) -> np.ndarray:
        """Contact flags (len(times) x 4, float) at the given times."""
        flags = self._tables()[0]
        return flags[np.searchsorted(np.asarray(self.event_times, dtype=float), np.asarray(times, dtype=float),
                                     side="right")].astype(float)
