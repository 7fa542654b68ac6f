"""Robot kinematic limits, and the pure functions that apply them to a whole fleet at once.

Two drive types, each a frozen, validated dataclass of limits:

* :class:`DiffDriveLimits` — two driven wheels a track width apart; turns in place.
* :class:`AckermannLimits` — a steered car; never turns tighter than
  ``wheelbase / tan(max_steer)``.

The functions below are the textbook relations applied element by element to numpy
arrays; the relations themselves, doctested against hand-computed answers, are the
compiled ones of :mod:`swarm.sim.kernels`, which the fleet runs. :class:`Fleet` holds the limits of every
robot as arrays (one entry per robot, mixed kinds) plus the actuator state, and
turns a desired body twist ``(v, omega)`` for every robot into the twist its
actuators can actually deliver this step. The physics (``swarm.sim.world``) then drives
each robot's body with that twist; here there is no pymunk and no world, so a
robot brain can use the same model to predict itself.

Example: a diff robot and a car, both asked for 0.5 m/s on a 0.5 m circle (1 rad/s):

    >>> fleet = Fleet([DiffDriveLimits(), AckermannLimits()])
    >>> for _ in range(100):  # 1 s at 100 Hz, from rest
    ...     v, omega = fleet.step([0.5, 0.5], [1.0, 1.0], dt=0.01)
    >>> v.tolist(), np.round(omega, 4).tolist()
    ([0.5, 0.5], [1.0, 0.9543])
    >>> np.round(fleet.min_turning_radius, 4).tolist()
    [0.0, 0.524]

The diff robot does it; the car cannot turn tighter than 0.524 m, so it steers at
its limit and turns at ``0.5/0.524`` rad/s instead.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comms import checks

__all__ = [
    "STEER_HOLD_SPEED",
    "AckermannLimits",
    "DiffDriveLimits",
    "Fleet",
    "Limits",
    "ackermann_steer",
    "ackermann_yaw_rate",
    "diff_drive_twist",
    "diff_drive_wheels",
    "unicycle_step",
]

FloatArray = NDArray[np.float64]

STEER_HOLD_SPEED = 1e-3
"""m/s; below this commanded speed a car cannot infer a steering angle from the twist
(``atan(L·ω/v)`` is undefined at ``v = 0``), so it holds its previous steering target."""


@dataclass(frozen=True)
class DiffDriveLimits:
    """Limits of a differential-drive robot.

    Args:
        track_width: distance between the two wheels, m.
        max_wheel_speed: largest wheel ground speed either way, m/s.
        max_wheel_accel: largest change of a wheel's speed, m/s².
    """

    track_width: float = 0.30
    max_wheel_speed: float = 1.0
    max_wheel_accel: float = 2.0

    def __post_init__(self) -> None:
        checks.positive("track_width", self.track_width)
        checks.positive("max_wheel_speed", self.max_wheel_speed)
        checks.positive("max_wheel_accel", self.max_wheel_accel)

    @property
    def max_speed(self) -> float:
        """Fastest straight-line speed, m/s: both wheels at full speed."""
        return self.max_wheel_speed

    @property
    def max_yaw_rate(self) -> float:
        """Fastest turn in place, rad/s: the wheels at full speed in opposite directions."""
        return 2.0 * self.max_wheel_speed / self.track_width

    @property
    def min_turning_radius(self) -> float:
        """0: a differential drive turns in place."""
        return 0.0


@dataclass(frozen=True)
class AckermannLimits:
    """Limits of a car-like (Ackermann, bicycle-model) robot.

    Args:
        wheelbase: distance between the axles, m.
        max_steer: largest steering angle either way, rad; below π/2.
        max_steer_rate: how fast the steering turns, rad/s.
        max_speed: fastest forward speed, m/s.
        min_speed: fastest reverse speed, m/s, as a negative number (0: no reverse).
        max_accel: largest change of speed, m/s².
    """

    wheelbase: float = 0.30
    max_steer: float = 0.52
    max_steer_rate: float = 2.0
    max_speed: float = 1.5
    min_speed: float = -0.5
    max_accel: float = 2.0

    def __post_init__(self) -> None:
        checks.positive("wheelbase", self.wheelbase)
        checks.positive("max_steer", self.max_steer)
        if not self.max_steer < math.pi / 2:
            raise ValueError(f"max_steer must be below π/2 rad, got {self.max_steer}")
        checks.positive("max_steer_rate", self.max_steer_rate)
        checks.positive("max_speed", self.max_speed)
        checks.number("min_speed", self.min_speed)
        if self.min_speed > 0:
            raise ValueError(f"min_speed must be ≤ 0 so the robot can stop, got {self.min_speed}")
        checks.positive("max_accel", self.max_accel)

    @property
    def min_turning_radius(self) -> float:
        """Tightest turn, m: ``wheelbase / tan(max_steer)`` (0.52 m for the defaults)."""
        return self.wheelbase / math.tan(self.max_steer)


Limits = DiffDriveLimits | AckermannLimits


def _elementwise(name: str, outputs: int = 1) -> np.vectorize:
    """The kernel ``name`` of :mod:`swarm.sim.kernels` applied element by element with numpy's
    broadcasting: the fleet's own arithmetic, for scripts and tests.

    The kernels are imported here, not with this module: the scenario files import it
    for the limits alone, and numba takes a good part of a second to import.
    """
    from swarm.sim import kernels

    return np.vectorize(getattr(kernels, name), otypes=[np.float64] * outputs)


def diff_drive_wheels(
    v: ArrayLike, omega: ArrayLike, track_width: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Return the ``(left, right)`` wheel speeds that produce the body twist ``(v, omega)``.

    Each wheel moves at the body speed plus or minus the rotation times half the track.

    >>> left, right = diff_drive_wheels(0.75, 5 / 3, 0.3)
    >>> float(left), float(right)
    (0.5, 1.0)
    """
    return _elementwise("diff_drive_wheels", 2)(v, omega, track_width)


def diff_drive_twist(
    left: ArrayLike, right: ArrayLike, track_width: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Return the body twist ``(v, omega)`` of wheel speeds ``(left, right)``; inverse of the above.

    >>> v, omega = diff_drive_twist([0.5, -1.0], [1.0, 1.0], 0.3)
    >>> v.tolist(), np.round(omega, 4).tolist()
    ([0.75, 0.0], [1.6667, 6.6667])
    """
    return _elementwise("diff_drive_twist", 2)(left, right, track_width)


def unicycle_step(pose: ArrayLike, v: ArrayLike, omega: ArrayLike, dt: float) -> FloatArray:
    """Advance poses ``(..., 3)`` = ``(x, y, theta)`` by a constant twist for ``dt``, exactly.

    A constant twist traces a circular arc (:func:`swarm.sim.kernels.unicycle`); theta is
    not wrapped. Wheel odometry integrates its poses with the same kernel, bit for bit.

    >>> unicycle_step([0.0, 0.0, 0.0], 1.0, 0.0, 2.0).tolist()
    [2.0, 0.0, 0.0]
    >>> np.round(unicycle_step([0.0, 0.0, 0.0], np.pi / 2, np.pi / 2, 1.0), 12).tolist()  # quarter circle
    [1.0, 1.0, 1.570796326795]
    """
    pose = np.asarray(pose, dtype=np.float64)
    parts = _elementwise("unicycle", 3)(pose[..., 0], pose[..., 1], pose[..., 2], v, omega, dt)
    return np.stack(parts, axis=-1)


def ackermann_yaw_rate(speed: ArrayLike, steer: ArrayLike, wheelbase: ArrayLike) -> FloatArray:
    """Return the yaw rate ``speed·tan(steer)/wheelbase`` of a bicycle-model car, rad/s.

    >>> round(float(ackermann_yaw_rate(1.0, np.pi / 4, 0.5)), 12)  # 45°: tan = 1
    2.0
    """
    return _elementwise("ackermann_yaw_rate")(speed, steer, wheelbase)


def ackermann_steer(v: ArrayLike, omega: ArrayLike, wheelbase: ArrayLike) -> FloatArray:
    """Return the steering angle ``atan(wheelbase·omega/v)`` that gives the twist's curvature.

    Reversing (``v < 0``) flips the sign, as in a real car. Undefined at ``v = 0``:
    :meth:`Fleet.step` holds the previous target instead.

    >>> round(float(ackermann_steer(1.0, 2.0, 0.5)), 6)  # inverse of the yaw-rate example
    0.785398
    >>> round(float(ackermann_steer(-1.0, 2.0, 0.5)), 6)
    -0.785398
    """
    return _elementwise("ackermann_steer")(v, omega, wheelbase)


class Fleet:
    """The drive limits and actuator state of every robot, applied to all of them at once.

    Robots of both kinds mix freely; index ``i`` is robot ``i`` everywhere. Per-robot
    parameter arrays are ``nan`` where a parameter does not apply to that robot's kind.
    One step is one call of :func:`swarm.sim.kernels.drive_step`, a loop over the robots.

    Attributes:
        limits: the limits objects, in robot order.
        is_ackermann: boolean mask, ``True`` for car-like robots.
        track_width, max_wheel_speed, max_wheel_accel: diff-drive parameters, ``(n,)``.
        wheelbase, max_steer, max_steer_rate, min_speed, max_accel: car parameters, ``(n,)``.
        max_speed: fastest forward speed of each robot, ``(n,)``.
        min_turning_radius: tightest turn of each robot, 0 for diff drives, ``(n,)``.
        wheels, speed, steer, steer_target: the actuator state (properties below).
    """

    def __init__(self, limits: Sequence[Limits]) -> None:
        for i, item in enumerate(limits):
            if not isinstance(item, DiffDriveLimits | AckermannLimits):
                raise TypeError(f"robot {i}: expected DiffDriveLimits or AckermannLimits, got {item!r}")
        self.limits: tuple[Limits, ...] = tuple(limits)
        self.is_ackermann = np.array([isinstance(item, AckermannLimits) for item in self.limits], dtype=bool)

        def column(name: str, kind: type) -> FloatArray:
            return np.array(
                [getattr(item, name) if isinstance(item, kind) else np.nan for item in self.limits],
                dtype=np.float64,
            )

        self.track_width = column("track_width", DiffDriveLimits)
        self.max_wheel_speed = column("max_wheel_speed", DiffDriveLimits)
        self.max_wheel_accel = column("max_wheel_accel", DiffDriveLimits)
        self.wheelbase = column("wheelbase", AckermannLimits)
        self.max_steer = column("max_steer", AckermannLimits)
        self.max_steer_rate = column("max_steer_rate", AckermannLimits)
        self.min_speed = column("min_speed", AckermannLimits)
        self.max_accel = column("max_accel", AckermannLimits)
        self.max_speed = np.array([item.max_speed for item in self.limits], dtype=np.float64)
        self.min_turning_radius = np.array(
            [item.min_turning_radius for item in self.limits], dtype=np.float64
        )
        self._drive_step: Callable[..., None] | None = None  # the kernel, with the first step
        self.reset()

    @property
    def n(self) -> int:
        """Number of robots."""
        return len(self.limits)

    @property
    def wheels(self) -> FloatArray:
        """``(n, 2)`` left and right wheel speeds, m/s (0 for cars); a copy."""
        return self._wheels.copy()

    @property
    def speed(self) -> FloatArray:
        """``(n,)`` each car's speed, m/s (0 for diff drives); a copy."""
        return self._speed.copy()

    @property
    def steer(self) -> FloatArray:
        """``(n,)`` each car's steering angle, rad (0 for diff drives); a copy."""
        return self._steer.copy()

    @property
    def steer_target(self) -> FloatArray:
        """``(n,)`` the steering angle each car is turning toward, rad; a copy."""
        return self._steer_target.copy()

    def reset(self) -> None:
        """Put every robot at rest, wheels straight."""
        self._wheels = np.zeros((self.n, 2))  # left, right; a car's stay 0
        self._speed, self._steer, self._steer_target = np.zeros(self.n), np.zeros(self.n), np.zeros(self.n)

    def step(self, cmd_v: ArrayLike, cmd_omega: ArrayLike, dt: float) -> tuple[FloatArray, FloatArray]:
        """Advance the actuators by ``dt`` toward the desired twists; return the achieved twists.

        Args:
            cmd_v: desired forward speed of each robot, m/s, shape ``(n,)`` (or a scalar).
            cmd_omega: desired yaw rate of each robot, rad/s, shape ``(n,)`` (or a scalar).
            dt: time step, s.

        Returns:
            ``(v, omega)``, each ``(n,)``: the body twist the actuators deliver at the
            end of the step (the two columns of :meth:`drive`'s table). A diff drive moves its wheels by
            :func:`swarm.sim.kernels.limit_wheels`. A car steers toward ``atan(L·ω/v)``
            (held when ``|v| ≤`` :data:`STEER_HOLD_SPEED`), clipped to ``±max_steer`` and
            rate-limited, changes speed within ``max_accel`` inside ``[min_speed,
            max_speed]``, and turns at ``v·tan(steer)/L``: its radius is never below
            :attr:`min_turning_radius`, whatever it is asked.

        Raises:
            ValueError: on a bad shape, a non-finite command or ``dt ≤ 0``.
        """
        twist = self.drive(cmd_v, cmd_omega, dt)
        return twist[:, 0], twist[:, 1]

    def drive(self, cmd_v: ArrayLike, cmd_omega: ArrayLike, dt: float) -> FloatArray:
        """:meth:`step`, the achieved twists as one new ``(n, 2)`` table of ``v, omega`` rows.

        The world keeps it as its :attr:`swarm.sim.world.World.drive_twist` and the wheel
        odometry reads it every step: one table written by the kernel, not two arrays
        stacked into one each step (a few µs a tick, whatever the robots).
        """
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive and finite, got {dt}")
        if self._drive_step is None:  # a fleet built for its limits alone never loads numba (_elementwise)
            from swarm.sim.kernels import drive_step

            self._drive_step = drive_step
        twist = np.empty((self.n, 2))
        self._drive_step(
            dt,
            STEER_HOLD_SPEED,
            self._command("cmd_v", cmd_v),
            self._command("cmd_omega", cmd_omega),
            self.is_ackermann,
            self.track_width,
            self.max_wheel_speed,
            self.max_wheel_accel,
            self.wheelbase,
            self.max_steer,
            self.max_steer_rate,
            self.min_speed,
            self.max_speed,
            self.max_accel,
            self._wheels,
            self._speed,
            self._steer,
            self._steer_target,
            twist,
        )
        return twist

    def _command(self, name: str, value: ArrayLike) -> FloatArray:
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape == ():
            arr = np.full(self.n, arr)
        elif arr.shape != (self.n,):
            raise ValueError(f"{name} must have shape ({self.n},) or be a scalar, got {arr.shape}")
        return arr
