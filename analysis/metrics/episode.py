"""Per-episode figures from recorded steps: first-event times and action smoothness.

Pure functions over arrays and event lists. Decisions:

* Time of the first event is the simulation time (seconds since reset) of the first step
  whose events contain one starting with the prefix; None when it never happens.
* Smoothness uses the 7 joint targets of steps 1.. (step 0's action is zeros by format):
  `action_speed_rms` is the RMS of their first difference / dt (rad/s), `action_accel_rms`
  of the second difference / dt^2 (rad/s^2) and `action_jerk_rms` of the third difference
  / dt^3 (rad/s^3). Too few steps -> NaN. (Golden files before December 2026 hold
  an `action_jerk_rms` that was the second difference, an acceleration.)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

FIRST_EVENT_PREFIXES: dict[str, tuple[str, str]] = {
    "pour": ("time_to_first_sphere_s", "sphere_in_target:"),
    "push": ("time_to_first_object_at_goal_s", "object_at_goal:"),
}
"""Task -> (metric name, event prefix) of the task's first-progress time."""


def first_event_time(
    times_ns: np.ndarray, events: Sequence[Sequence[str]], prefix: str
) -> float | None:
    """Seconds until the first event starting with `prefix`, or None.

    Args:
        times_ns: (T,) step times, integer nanoseconds.
        events: T sequences of event strings.
        prefix: e.g. "sphere_in_target:".
    """
    if len(times_ns) != len(events):
        raise ValueError(f"{len(times_ns)} times but {len(events)} event lists")
    for t, evs in zip(times_ns, events, strict=True):
        if any(e.startswith(prefix) for e in evs):
            return float(t) / 1e9
    return None


def action_smoothness(actions: np.ndarray, dt: float) -> dict[str, float]:
    """RMS speed, acceleration and jerk of joint-target sequences (finite differences).

    Args:
        actions: (T, J) joint targets of consecutive steps (step 0 already dropped).
        dt: Control period, seconds.

    Returns:
        `action_speed_rms` (rad/s; NaN if T < 2), `action_accel_rms` (rad/s^2; NaN if
        T < 3) and `action_jerk_rms` (rad/s^3; NaN if T < 4).
    """
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"actions must be (T, J), got {a.shape}")
    if dt <= 0:
        raise ValueError(f"dt must be positive, got {dt}")
    out = {}
    for order, name in ((1, "action_speed_rms"), (2, "action_accel_rms"), (3, "action_jerk_rms")):
        diff = np.diff(a, n=order, axis=0) / dt**order  # (T - order, J)
        out[name] = float(np.sqrt(np.mean(diff**2))) if a.shape[0] > order else float("nan")
    return out
