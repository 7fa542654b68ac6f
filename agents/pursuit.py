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
  heading.

>>> cfg = PursuitConfig(max_speed=1.0)
>>> v, w = pursuit_command(np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0]), np.array([0.5, 0.0]), cfg)
>>> round(v, 3), round(w, 3)
(1.0, 0.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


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


def pursuit_command(
    pose: NDArray[np.float64],
    slot: NDArray[np.float64],
    slot_velocity: NDArray[np.float64],
    config: PursuitConfig,
) -> tuple[float, float]:
    """The body twist ``(v, ω)`` that brings a robot at ``pose`` onto a moving ``slot``.

    Args:
        pose: ``(x, y, θ)`` of the robot.
        slot: ``(x, y)`` where it should be now.
        slot_velocity: ``(vx, vy)`` of the slot.
        config: gains and limits.
    """
    x, y, theta = pose
    heading = np.array([math.cos(theta), math.sin(theta)])
    error = slot - np.array([x, y])
    slot_speed = float(np.hypot(*slot_velocity))
    if slot_speed < 1e-3 and float(np.hypot(*error)) < config.stop_radius:
        return 0.0, 0.0
    goal = slot + slot_velocity * config.lookahead_s
    to_goal = goal - np.array([x, y])
    distance = max(float(np.hypot(*to_goal)), config.min_lookahead)
    alpha = math.atan2(to_goal[1], to_goal[0]) - theta
    alpha = math.atan2(math.sin(alpha), math.cos(alpha))
    speed = float(slot_velocity @ heading) + config.gain * float(error @ heading)
    if config.min_turning_radius == 0.0 and abs(alpha) > config.turn_in_place:
        return 0.0, config.heading_gain * alpha
    speed = min(max(speed, 0.0), config.max_speed)
    # Beyond ±90° pure pursuit's 2 sin α / L falls back towards zero; keep turning hard instead.
    curvature = 2.0 * (math.sin(alpha) if abs(alpha) <= math.pi / 2 else math.copysign(1.0, alpha)) / distance
    if config.min_turning_radius > 0.0:
        limit = 1.0 / config.min_turning_radius
        curvature = min(max(curvature, -limit), limit)
        if abs(alpha) > math.pi / 2:  # behind: loop round to it at full lock
            curvature = math.copysign(limit, alpha)
            speed = max(speed, 0.3 * config.max_speed)
    return speed, speed * curvature
