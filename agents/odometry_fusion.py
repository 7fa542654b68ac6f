"""Wheel odometry fused with a gyro and an accelerometer: a wheeled leader's own pose and velocity.

Each sensor alone drifts in its own way. Wheel odometry's heading is wrong by a
fixed fraction of every turn (a miscalibrated track width) and wanders with
slip, but it has no bias: standing still it reads no turn. A MEMS gyro is smooth
and sees every turn, but its zero-rate offset integrates into a heading error
that grows linearly with time (an MPU-6050 is allowed ±20 °/s before
calibration). Between them a **complementary filter** takes the heading from
the gyro at high frequency and from the odometry at low frequency, and a
proportional-integral correction estimates the gyro's bias on the way (the
explicit complementary filter of Mahony, Hamel & Pflimlin, *Nonlinear
complementary filters on the special orthogonal group*, IEEE TAC 53(5), 2008,
reduced here to the one yaw angle). The forward speed is fused the same way:
the accelerometer integrated at high frequency, the odometry's distance over
time at low frequency, with the accelerometer's forward bias estimated.

The position advances by the odometry's distance along the fused heading, as an
arc: with exact inputs the estimate follows a circular arc exactly, whatever the
two sensors' rates.

Frames: the **navigation frame** is the robot's pose at ``t0`` (or the pose
given then). Headings are not wrapped. Inputs follow this project's sensor
conventions: an IMU sample at ``t`` is the *mean* body-frame acceleration and
yaw rate over the time since the previous sample (``swarm.sim.imu``), and an
odometry increment at ``t`` is the travel and heading change since the previous
increment (``swarm.sim.odometry``). Both streams start at ``t0``; pushes of
both must come in time order.

Example: a robot on a circle of 1 m at 0.5 m/s, odometry at 20 Hz, gyro at 10 Hz:

    >>> fusion = OdometryFusion(speed0=0.5)
    >>> for k in range(1, 201):
    ...     t = k * 0.05
    ...     fusion.push_odometry(t, 0.5 * 0.05, 0.5 * 0.05)
    ...     if k % 2 == 0:
    ...         turn = 0.5 * 0.1  # the mean acceleration over 0.1 s, in the body frame at its end
    ...         fusion.push_imu(t, [0.5 * (1 - math.cos(turn)) / 0.1, 0.5 * math.sin(turn) / 0.1], 0.5)
    >>> s = fusion.state()
    >>> [round(v, 9) for v in (s.x, s.y, s.theta, s.speed)]  # 10 s: 5 rad round the circle
    [-0.958924275, 0.716337815, 5.0, 0.5]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comms import checks

_EPS = 1e-9
"""Seconds of slack when checking that pushes come in time order (sums of dt round)."""


@dataclass(frozen=True)
class FusionConfig:
    """How fast each slow sensor corrects the fast one.

    Both corrections are critically damped proportional-integral loops: a time
    constant ``τ`` gives gains ``2/τ`` and ``1/τ²``.

    Attributes:
        heading_tau: s; the odometry's heading pulls the gyro's over about this long.
            Longer trusts the gyro more (better through slip), shorter removes bias faster.
            ``None``: the heading is the gyro's alone (:data:`GYRO_HEADING`).
        speed_tau: s; the odometry's speed pulls the accelerometer's over about this long.
        estimate_gyro_bias: learn the gyro's zero-rate offset (the integral term).
        estimate_accel_bias: learn the accelerometer's forward offset.
    """

    heading_tau: float | None = 2.0
    speed_tau: float = 0.5
    estimate_gyro_bias: bool = True
    estimate_accel_bias: bool = True

    def __post_init__(self) -> None:
        if self.heading_tau is not None:
            checks.positive("heading_tau", self.heading_tau)
        checks.positive("speed_tau", self.speed_tau)
        for name in ("estimate_gyro_bias", "estimate_accel_bias"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")


GYRO_HEADING = FusionConfig(heading_tau=None, estimate_gyro_bias=False)
"""For a robot whose gyro was calibrated at rest: the heading from the gyro alone, the distance and
speed from the wheels.

Calibrated standing still, an MPU-6050's remaining offset is its noise over the window and its
bias walk, about 0.01 rad of heading a minute; the wheels' heading is off by 1 % of every turn
(a diff drive's track width) or, for a car with a 0.5° steering trim, by 0.03 rad every metre,
and a filter that pulls the gyro toward it (and learns that error as the gyro's bias) inherits
it. Over minutes the gyro's walk grows as t^1.5 (0.3 rad after ten); nothing absolute corrects
either.
"""


@dataclass(frozen=True)
class FusionState:
    """The estimate at time ``t`` (the latest push), in the navigation frame.

    Attributes:
        t: s.
        x, y: position, m.
        theta: heading, rad (not wrapped).
        vx, vy: velocity, m/s.
        speed: forward speed, m/s (negative when reversing).
        yaw_rate: rad/s, bias-corrected.
        gyro_bias: the estimated zero-rate offset, rad/s.
        accel_bias: the estimated forward accelerometer offset, m/s².
    """

    t: float
    x: float
    y: float
    theta: float
    vx: float
    vy: float
    speed: float
    yaw_rate: float
    gyro_bias: float
    accel_bias: float

    @property
    def pose(self) -> NDArray[np.float64]:
        """``(x, y, theta)`` as an array."""
        return np.array([self.x, self.y, self.theta])


class OdometryFusion:
    """The complementary filter of one wheeled robot; see the module docstring.

    Args:
        pose0: ``(x, y, theta)`` at ``t0``; the navigation frame's origin by default.
        t0: when both sensor streams start, s.
        speed0: forward speed at ``t0``, m/s.
        yaw_rate0: yaw rate at ``t0``, rad/s: carries the heading until the first sample.
        config: the filter's time constants.
    """

    def __init__(
        self,
        pose0: ArrayLike = (0.0, 0.0, 0.0),
        t0: float = 0.0,
        speed0: float = 0.0,
        yaw_rate0: float = 0.0,
        config: FusionConfig | None = None,
    ) -> None:
        pose = np.asarray(pose0, dtype=np.float64)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"pose0 must be three finite numbers (x, y, theta), got {pose0!r}")
        self.config = FusionConfig() if config is None else config
        t0 = checks.number("t0", t0)
        self._t = t0  # the latest push
        self._x, self._y = float(pose[0]), float(pose[1])  # at the latest odometry push
        self._theta = float(pose[2])  # fused heading at self._t
        self._omega = checks.number("yaw_rate0", yaw_rate0)  # carries the heading between samples
        self._speed = checks.number("speed0", speed0)
        self._gyro_bias = 0.0
        self._accel_bias = 0.0
        self._gyro = math.nan  # the latest gyro reading (the rate is it less the bias)
        self._t_imu = t0
        self._carried = 0.0  # heading change since the last gyro sample that a gyro sample replaces
        self._have_imu = False
        self._t_odo = t0
        self._theta_at_odo = self._theta  # fused heading at the latest odometry push
        self._theta_odo = self._theta  # the odometry's own heading: the start plus its increments

    def push_imu(self, t: float, accel_body: ArrayLike, gyro_z: float) -> None:
        """One IMU sample: mean body-frame acceleration ``(ax, ay)`` and yaw rate since the last one.

        The gyro's turn over the sample period replaces the heading carried
        forward since the previous sample. The speed follows exactly from the mean
        acceleration: with ``Δθ`` the period's turn, the forward speed at the end is
        ``ax·T + v_start·cos Δθ`` (``ay`` is not used: a wheeled robot does not slide).
        """
        accel = np.asarray(accel_body, dtype=np.float64)
        if accel.shape != (2,) or not np.all(np.isfinite(accel)):
            raise ValueError(f"accel_body must be two finite numbers, got {accel_body!r}")
        gyro = checks.number("gyro_z", gyro_z)
        self._advance(t)
        period = self._t - self._t_imu
        if not period > 0:
            raise ValueError(f"an IMU sample at {t} covers no time after the previous one at {self._t_imu}")
        rate = gyro - self._gyro_bias
        turn = rate * period
        self._theta += turn - self._carried
        self._carried = 0.0
        self._omega = rate
        self._gyro = gyro
        self._speed = (float(accel[0]) - self._accel_bias) * period + self._speed * math.cos(turn)
        self._t_imu = self._t
        self._have_imu = True

    def push_odometry(self, t: float, d_forward: float, d_theta: float | None = None) -> None:
        """One odometry increment: forward travel and (optionally) heading change since the last one.

        Without ``d_theta`` (a car with no steering sensor, say) the heading is the
        gyro's alone for this interval.
        """
        d = checks.number("d_forward", d_forward)
        turn = None if d_theta is None else checks.number("d_theta", d_theta)
        self._advance(t)
        period = self._t - self._t_odo
        if not period > 0:
            raise ValueError(f"an odometry increment at {t} covers no time after the previous one")
        cfg = self.config
        if turn is None:
            self._theta_odo += self._theta - self._theta_at_odo  # no news: follow the fused heading
        else:
            self._theta_odo += turn
        if not self._have_imu:
            # No gyro yet: the heading is the odometry's, and a gyro sample will replace this part.
            if turn is not None:
                self._carried += self._theta_odo - self._theta
                self._theta = self._theta_odo
                self._omega = turn / period
        elif cfg.heading_tau is not None:
            residual = self._theta_odo - self._theta
            self._theta += min(2.0 * period / cfg.heading_tau, 1.0) * residual
            if cfg.estimate_gyro_bias:
                self._gyro_bias -= period / cfg.heading_tau**2 * residual
                self._omega = self._gyro - self._gyro_bias
        self._x, self._y = _arc(self._x, self._y, self._theta_at_odo, self._theta, d)
        self._theta_at_odo = self._theta
        speed = d / period
        if not self._have_imu:
            self._speed = speed
        else:
            residual = speed - self._speed
            self._speed += min(2.0 * period / cfg.speed_tau, 1.0) * residual
            if cfg.estimate_accel_bias:
                self._accel_bias -= period / cfg.speed_tau**2 * residual
        self._t_odo = self._t

    def state(self) -> FusionState:
        """The estimate at the latest push; the position carried forward from the latest odometry."""
        x, y = _arc(self._x, self._y, self._theta_at_odo, self._theta, self._speed * (self._t - self._t_odo))
        c, s = math.cos(self._theta), math.sin(self._theta)
        return FusionState(
            t=self._t,
            x=x,
            y=y,
            theta=self._theta,
            vx=self._speed * c,
            vy=self._speed * s,
            speed=self._speed,
            yaw_rate=self._omega,
            gyro_bias=self._gyro_bias,
            accel_bias=self._accel_bias,
        )

    def _advance(self, t: float) -> None:
        """Carry the heading forward to ``t`` at the current rate."""
        t = checks.number("t", t)
        if t < self._t - _EPS:
            raise ValueError(f"time went backwards: {t} after {self._t}")
        t = max(t, self._t)
        step = self._omega * (t - self._t)
        self._theta += step
        self._carried += step
        self._t = t


def _arc(x: float, y: float, theta0: float, theta1: float, distance: float) -> tuple[float, float]:
    """``(x, y)`` moved ``distance`` along the circular arc turning from ``theta0`` to ``theta1``.

    The chord is ``distance·sin(Δθ/2)/(Δθ/2)`` along the mean heading.

    >>> [round(v, 12) for v in _arc(0.0, 0.0, 0.0, math.pi, math.pi)]  # half a unit circle
    [0.0, 2.0]
    """
    turn = theta1 - theta0
    half = 0.5 * turn
    # sin(h)/h; below 1e-4 its series to h², whose error (h⁴/120) is under 1e-18.
    ratio = math.sin(half) / half if abs(half) > 1e-4 else 1.0 - half * half / 6.0
    chord = distance * ratio
    mid = theta0 + half
    return x + chord * math.cos(mid), y + chord * math.sin(mid)
