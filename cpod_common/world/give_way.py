"""The give-way rule at a conflict zone, written once for the world's drivers and the planner's model.

A vehicle that must yield at a zone (the other route has priority) stops ``stop_margin`` before it, unless it
has committed to the zone: it is past that stop point, or cannot stop for it any more at ``max_decel``. It
stops when a vehicle on the other route, not yet ``exit_margin`` past the zone by its rear and within
``approach`` of its entry, would reach it (by its front) before the yielding vehicle has cleared it,
accelerating at ``accel`` up to ``v_max``, plus ``yield_margin``.

:class:`cpod_common.world.driver_model.DriverModel` calls these functions as they are, with the drivers'
constants and the objects each driver perceives. :mod:`cpod_common.planning.cpod_kernels` compiles the same
functions with numba and folds them into its step, with the model's constants (``max_decel`` and ``v_max``
infinite, ``half_length`` 0) and its own sight check of who a vehicle sees. So each is self-contained (no call to
another plain function) and uses only ``math`` and arithmetic that numba compiles as Python runs it.

Numba's disk cache does not notice a change in a module that a cached kernel inlines: after editing this file,
delete the kernels' cache (``find cpod_common -name '*.nbi' -delete``) or the planner keeps the old rule.
"""

from __future__ import annotations

import math

INF = math.inf


def stop_point(s: float, v: float, length: float, enter: float, stop_margin: float, max_decel: float) -> float:
    """Where a vehicle at ``s`` [m] and ``v`` [m/s] stops to give way at a zone entered at ``enter``, or inf once it
    has committed to the zone: past the stop point (by more than 0.5 m), or unable to stop before it."""
    stop = enter - stop_margin - 0.5 * length
    if not s < stop + 0.5:
        return INF
    if v * v / (2.0 * max_decel) > stop - s + 0.5:
        return INF
    return stop


def clear_time(s: float, v: float, length: float, exit_: float, accel: float, v_max: float) -> float:
    """Time [s] until a vehicle at ``s`` [m] and ``v`` [m/s] has cleared a zone that ends at ``exit_`` (its rear
    past the end), accelerating at ``accel`` up to ``v_max`` (may be inf)."""
    distance = exit_ - s + 0.5 * length
    if distance <= 0.0:
        return 0.0
    v_max = max(v_max, v, 0.5)
    d_acc = (v_max * v_max - v * v) / (2.0 * accel)
    if distance <= d_acc:
        return (math.sqrt(v * v + 2.0 * accel * distance) - v) / accel
    return (v_max - v) / accel + (distance - d_acc) / v_max


def must_wait_for(s_other: float, v_other: float, half_length: float, enter_other: float, exit_other: float,
                  t_clear: float, exit_margin: float, approach: float, yield_margin: float) -> bool:
    """Whether a vehicle at ``s_other`` on the other route (``half_length`` from its centre to each bumper)
    makes the yielding vehicle wait: it is not yet ``exit_margin`` past the zone by its rear, is within
    ``approach`` of the zone's entry, and reaches it by its front within ``t_clear + yield_margin``."""
    if not s_other - half_length < exit_other + exit_margin or not enter_other - s_other < approach:
        return False
    eta = max(enter_other - s_other - half_length, 0.0) / max(v_other, 0.5)
    return eta < t_clear + yield_margin
