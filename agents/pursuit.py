"""Tracking a moving reference point: pure pursuit with a feed-forward speed.

A follower's reference is its formation slot, a point that moves with the
(reconstructed) leader. The controller:

* speed: the slot's own speed plus a proportional term on the along-track
  error, so the follower catches up when behind and waits when ahead;
* steering: pure pursuit towards a lookahead point (the slot extrapolated
  ``lookahead_s`` ahead along its velocity, never closer than
  ``min_lookahead``), curvature ``κ = 2 sin α / L``;
* an Ackermann robot's curvature is clipped to ``1/min_turning_radius``
  (it loops round to a point it cannot turn to); a differential robot turns
  in place when the target is more than ``turn_in_place`` radians off its
  heading;
* a robot just past a slot that has stopped (a leader that braked harder than
  the robot can) backs into it, steering its rear by pure pursuit, within
  :data:`REVERSE_RADIUS` of it.

>>> cfg = PursuitConfig(max_speed=1.0)
>>> v, w = pursuit_command(np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0]), np.array([0.5, 0.0]), cfg)
>>> round(v, 3), round(w, 3)
(1.0, 0.0)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import NDArray

REVERSE_RADIUS = 1.0
"""m: a robot this near a slot it has overshot, a slot standing still, backs into it."""

REVERSE_SLOT_SPEED = 0.05
"""m/s: below this a slot is taken as standing (a formation that has stopped)."""


@dataclass(frozen=True)
class PursuitConfig:
    """Gains and limits of the tracking controller.

    Args:
        lookahead_s: how far ahead along the slot's velocity to aim, seconds.
        min_lookahead: shortest lookahead distance, metres.
        gain: along-track gain, 1/s.
        max_speed: the robot's top speed, m/s.
        min_turning_radius: 0 for a robot that can turn in place.
        turn_in_place: heading error beyond which a diff-drive robot rotates on
            the spot, radians.
        heading_gain: rotation rate per radian of heading error when turning in
            place, 1/s.
        stop_radius: within this distance of a slot that does not move, stop.
    """

    lookahead_s: float = 0.8
    min_lookahead: float = 0.4
    gain: float = 1.0
    max_speed: float = 1.0
    min_turning_radius: float = 0.0
    turn_in_place: float = math.pi / 2
    heading_gain: float = 2.0
    stop_radius: float = 0.05

    def __post_init__(self) -> None:
        for name in ("lookahead_s", "min_lookahead", "gain", "max_speed", "heading_gain"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.min_turning_radius < 0:
            raise ValueError(f"min_turning_radius must be >= 0, got {self.min_turning_radius}")


@dataclass(frozen=True)
class PursuitGains:
    """Many robots' :class:`PursuitConfig` as one array per field, for :func:`pursuit_commands`."""

    lookahead_s: NDArray[np.float64]
    min_lookahead: NDArray[np.float64]
    gain: NDArray[np.float64]
    max_speed: NDArray[np.float64]
    min_turning_radius: NDArray[np.float64]
    turn_in_place: NDArray[np.float64]
    heading_gain: NDArray[np.float64]
    stop_radius: NDArray[np.float64]
    turns_in_place: NDArray[np.bool_] = field(init=False)
    max_curvature: NDArray[np.float64] = field(init=False)

    def __post_init__(self) -> None:
        # Derived once: which rows turn in place, and the curvature each may reach.
        object.__setattr__(self, "turns_in_place", self.min_turning_radius == 0.0)
        with np.errstate(divide="ignore"):
            object.__setattr__(self, "max_curvature", 1.0 / self.min_turning_radius)

    @classmethod
    def stack(cls, configs: Sequence[PursuitConfig]) -> PursuitGains:
        """One row per config, in order."""
        return cls(
            **{
                f.name: np.array([getattr(c, f.name) for c in configs], dtype=np.float64)
                for f in fields(PursuitConfig)
            }
        )


def pursuit_commands(
    pose: NDArray[np.float64],
    slot: NDArray[np.float64],
    slot_velocity: NDArray[np.float64],
    gains: PursuitGains,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The body twists ``(v, ω)``, each ``(k,)``, that bring ``k`` robots onto their moving slots.

    The controller of the module docstring, row by row: ``pose`` is ``(k, 3)``,
    ``slot`` and ``slot_velocity`` ``(k, 2)``, ``gains`` has ``k`` rows.
    """
    x, y, theta = pose[:, 0], pose[:, 1], pose[:, 2]
    cos, sin = np.cos(theta), np.sin(theta)
    ex, ey = slot[:, 0] - x, slot[:, 1] - y
    vx, vy = slot_velocity[:, 0], slot_velocity[:, 1]
    parked = (np.hypot(vx, vy) < 1e-3) & (np.hypot(ex, ey) < gains.stop_radius)
    gx, gy = ex + vx * gains.lookahead_s, ey + vy * gains.lookahead_s
    distance = np.maximum(np.hypot(gx, gy), gains.min_lookahead)
    alpha = np.arctan2(gy, gx) - theta
    alpha = np.arctan2(np.sin(alpha), np.cos(alpha))
    speed = np.minimum(
        np.maximum((vx * cos + vy * sin) + gains.gain * (ex * cos + ey * sin), 0.0), gains.max_speed
    )
    behind = np.abs(alpha) > np.pi / 2
    spin = gains.turns_in_place & (np.abs(alpha) > gains.turn_in_place)
    # Beyond ±90° pure pursuit's 2 sin α / L falls back towards zero; keep turning hard instead.
    curvature = 2.0 * np.where(behind, np.sign(alpha), np.sin(alpha)) / distance
    limit = gains.max_curvature
    curvature = np.minimum(np.maximum(curvature, -limit), limit)
    car_behind = behind & ~gains.turns_in_place  # behind a car: loop round to it at full lock
    if car_behind.any():
        curvature = np.where(car_behind, np.copysign(limit, alpha), curvature)
        speed = np.where(car_behind, np.maximum(speed, 0.3 * gains.max_speed), speed)
    v = np.where(parked | spin, 0.0, speed)
    omega = np.where(parked, 0.0, np.where(spin, gains.heading_gain * alpha, speed * curvature))
    # Just past a slot that has stopped (it braked harder than the robot could): back into it,
    # pure pursuit with the robot's rear as its front, rather than loop or turn round to it.
    back = behind & ~parked & (np.hypot(vx, vy) < REVERSE_SLOT_SPEED) & (np.hypot(ex, ey) < REVERSE_RADIUS)
    if back.any():
        rear = np.arctan2(np.sin(alpha - np.pi), np.cos(alpha - np.pi))
        reverse = np.maximum(gains.gain * (ex * cos + ey * sin), -gains.max_speed)
        bend = np.minimum(
            np.maximum(2.0 * np.sin(rear) / np.maximum(np.hypot(ex, ey), gains.min_lookahead), -limit), limit
        )
        v = np.where(back, reverse, v)
        omega = np.where(back, -reverse * bend, omega)
    return v, omega


def pursuit_command(
    pose: NDArray[np.float64],
    slot: NDArray[np.float64],
    slot_velocity: NDArray[np.float64],
    config: PursuitConfig,
) -> tuple[float, float]:
    """The body twist ``(v, ω)`` that brings one robot at ``pose`` onto a moving ``slot``.

    :func:`pursuit_commands` for a single robot.

    Args:
        pose: ``(x, y, θ)`` of the robot.
        slot: ``(x, y)`` where it should be now.
        slot_velocity: ``(vx, vy)`` of the slot.
        config: gains and limits.
    """
    v, omega = pursuit_commands(
        np.asarray(pose, dtype=np.float64)[None],
        np.asarray(slot, dtype=np.float64)[None],
        np.asarray(slot_velocity, dtype=np.float64)[None],
        PursuitGains.stack([config]),
    )
    return float(v[0]), float(omega[0])
