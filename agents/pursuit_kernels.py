"""The compiled loop of :func:`agents.pursuit.pursuit_commands`: the tracking controller, one robot
at a time, on a table of the robots' gains.

Kept apart from the controller's interface so that importing the brains (a scenario, a command's
parser) does not load numba: :class:`agents.pursuit.PursuitGains` imports this module when it is
first built (a run builds its gains with itself; a brain when its robot first follows). The
arithmetic is that of :mod:`agents.pursuit`'s docstring for one robot, written as on paper, each
expression in the order of operations of the numpy code it replaced (whose copy the tests keep
as the reference); no
``fastmath`` (no reassociation, no fused multiply-add). ``sin``, ``cos``, ``atan2`` and ``hypot``
come from the C library, as numpy's own do on CPUs without AVX-512 (on one with it numpy has
vectorised ``arctan2`` of its own, which may differ in the last bit).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.types import float64, void

# The gains table: one row per robot, one column per field of agents.pursuit.PursuitConfig, in order.
LOOKAHEAD_S = 0
MIN_LOOKAHEAD = 1
GAIN = 2
MAX_SPEED = 3
MIN_TURNING_RADIUS = 4
TURN_IN_PLACE = 5
HEADING_GAIN = 6
STOP_RADIUS = 7
COLUMNS = 8

PARKED_SLOT_SPEED = 1e-3
"""m/s: a slot slower than this, with the robot within its stop radius, parks the robot."""

REVERSE_RADIUS = 1.0
"""m: a robot this near a slot it has overshot, a slot standing still, backs into it."""

REVERSE_SLOT_SPEED = 0.05
"""m/s: below this a slot is taken as standing (a formation that has stopped)."""


@njit(cache=True)
def clip(x: float, limit: float) -> float:
    """``x`` clipped into ``[−limit, limit]`` (``limit`` may be ``inf``).

    >>> clip(3.0, 2.0), clip(-3.0, 2.0), clip(1.0, math.inf)
    (2.0, -2.0, 1.0)
    """
    return min(max(x, -limit), limit)


@njit(void(float64[:, :], float64[:, :], float64[:, :], float64[:, :], float64[:], float64[:]), cache=True)
def pursuit(
    pose: np.ndarray,
    slot: np.ndarray,
    slot_velocity: np.ndarray,
    gains: np.ndarray,
    v: np.ndarray,
    omega: np.ndarray,
) -> None:
    """Write into ``v`` and ``omega`` the twist that brings each robot ``i`` from ``pose[i]`` onto its
    moving ``slot[i]`` (velocity ``slot_velocity[i]``) with the gains of ``gains[i]``.

    Row by row: parked within the stop radius of a slot that does not move; otherwise the slot's
    own speed along the heading plus the along-track error times the gain, clipped to
    ``[0, max_speed]``, steering by pure pursuit (``κ = 2 sin α / L``) towards the slot a lookahead
    ahead. A target more than 90° off turns at full curvature (a car at full lock, at 30 % of its
    top speed at least), a diff drive beyond its ``turn_in_place`` angle rotates on the spot, and
    a robot just past a slot that has stopped backs into it.
    """
    half_turn = math.pi / 2
    for i in range(pose.shape[0]):
        x, y, theta = pose[i, 0], pose[i, 1], pose[i, 2]
        radius = gains[i, MIN_TURNING_RADIUS]
        turns_in_place = radius == 0.0
        limit = math.inf if turns_in_place else 1.0 / radius  # the curvature it may reach
        cos, sin = math.cos(theta), math.sin(theta)
        ex, ey = slot[i, 0] - x, slot[i, 1] - y
        vx, vy = slot_velocity[i, 0], slot_velocity[i, 1]
        slot_speed, gap = math.hypot(vx, vy), math.hypot(ex, ey)
        parked = slot_speed < PARKED_SLOT_SPEED and gap < gains[i, STOP_RADIUS]
        gx, gy = ex + vx * gains[i, LOOKAHEAD_S], ey + vy * gains[i, LOOKAHEAD_S]
        distance = max(math.hypot(gx, gy), gains[i, MIN_LOOKAHEAD])
        alpha = math.atan2(gy, gx) - theta
        alpha = math.atan2(math.sin(alpha), math.cos(alpha))
        along = ex * cos + ey * sin  # the along-track error
        speed = min(max((vx * cos + vy * sin) + gains[i, GAIN] * along, 0.0), gains[i, MAX_SPEED])
        behind = abs(alpha) > half_turn
        spin = turns_in_place and abs(alpha) > gains[i, TURN_IN_PLACE]
        # Beyond ±90° pure pursuit's 2 sin α / L falls back towards zero; keep turning hard instead.
        curvature = clip(2.0 * (math.copysign(1.0, alpha) if behind else math.sin(alpha)) / distance, limit)
        if behind and not turns_in_place:  # behind a car: loop round to it at full lock
            curvature = math.copysign(limit, alpha)
            speed = max(speed, 0.3 * gains[i, MAX_SPEED])
        if parked:
            v[i], omega[i] = 0.0, 0.0
        elif spin:
            v[i], omega[i] = 0.0, gains[i, HEADING_GAIN] * alpha
        else:
            v[i], omega[i] = speed, speed * curvature
        # Just past a slot that has stopped (it braked harder than the robot could): back into it,
        # pure pursuit with the robot's rear as its front, rather than loop or turn round to it.
        if behind and not parked and slot_speed < REVERSE_SLOT_SPEED and gap < REVERSE_RADIUS:
            rear = math.atan2(math.sin(alpha - math.pi), math.cos(alpha - math.pi))
            reverse = max(gains[i, GAIN] * along, -gains[i, MAX_SPEED])
            bend = clip(2.0 * math.sin(rear) / max(gap, gains[i, MIN_LOOKAHEAD]), limit)
            v[i], omega[i] = reverse, -reverse * bend
