"""The leader's estimator: IMU samples in, navigation-frame accelerations out.

A body-mounted accelerometer measures acceleration in the *body* frame, which
turns with the robot. Two estimators:

* ``paper``: the body-frame samples as they are, as the reference paper uses
  them. Right for a leader that never turns (or a person carrying the sensor
  in a fixed orientation); wrong as soon as the body rotates.
* ``fused``: the gyro's z rate integrated into a heading, and each sample
  rotated by it into the navigation frame: the leader's frame at start.
* ``odometry``: for a wheeled leader, its wheel odometry fused with the gyro
  and the accelerometer (:class:`agents.odometry_fusion.FusionBank`, fed by
  :meth:`LeaderEstimator.push_odometry`); what it encodes is the fused
  velocity's change over each sample period, so the stream describes the fused
  estimate, and the leader steers its stream onto the fused path.

In the ``odometry`` mode every robot also knows its own pose better than its
wheels alone do: :meth:`LeaderEstimator.own_pose` is its odometry's travel
along its gyro's heading (calibrated at rest, :data:`agents.odometry_fusion.GYRO_HEADING`),
in its odometry frame, the pose a follower tracks its slot from.

The two filters of that mode are two rows (:data:`NAV`, :data:`OWN`) of a
:class:`agents.odometry_fusion.FusionBank`: of a bank of the robot's own, or,
where one computer hosts many brains, of the bank its host keeps for all of
them (:meth:`agents.hosting.FlockHost.estimator`). Sharing a bank is hosting,
not knowledge: the estimator reads and writes only its own rows, and a row's
numbers are the same in either bank; the host only saves a compiled call per
robot per reading (the readings are staged, and the bank takes them all at once).

Both can first **calibrate**: the leader stands still for ``calibrate_s``
seconds, the mean of its samples is the sensors' bias (an MPU-6050's zero-g
offset is up to ±50 mg, which integrated twice is hundreds of metres a minute),
and it is subtracted from then on. Samples inside the window are reported as
zero, since the leader is at rest by contract.

The estimator also integrates its own output (velocity Verlet, from rest): the
leader's own idea of its path, the reference for measuring the codec alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.odometry_fusion import GYRO_HEADING, FusionBank
from agents.reconstruct import VerletStream

MODES = ("paper", "fused", "odometry")

NAV, OWN = 0, 1
"""A robot's two rows of a fusion bank, in the order it takes them: the estimate its stream follows
(in the navigation frame, then the stream's), and its own pose in its odometry frame."""


@dataclass(frozen=True)
class EstimatorConfig:
    """How the leader turns IMU samples into what it sends.

    Args:
        mode: ``paper`` (body frame as measured), ``fused`` (rotated by the
            gyro-integrated heading) or ``odometry`` (wheel odometry, gyro and
            accelerometer fused; a wheeled leader).
        calibrate_s: length of the at-rest window used to estimate biases; 0 for none.
    """

    mode: str = "fused"
    calibrate_s: float = 1.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"estimator mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.calibrate_s < 0:
            raise ValueError(f"calibrate_s must be >= 0, got {self.calibrate_s}")


class Calibration:
    """Robots' at-rest windows: the mean of each one's IMU samples in its window is its sensors' bias.

    A robot stands still for ``seconds`` from ``t0`` (it boots there); an
    MPU-6050's zero-g offset is up to ±50 mg, which integrated twice is hundreds
    of metres a minute, so the mean of what it reads meanwhile is subtracted from
    then on. One row per robot: a leader's estimator has one, a computer hosting
    many followers one for all of them (:class:`OwnPoses`).
    """

    def __init__(self, n: int, t0: float, seconds: float) -> None:
        self.t0, self.seconds = t0, seconds
        self.accel_bias = np.zeros((n, 2))
        self.gyro_bias = np.zeros(n)
        self._sums = np.zeros(
            (n, 3)
        )  # running sums: their quotient is numpy's mean of the samples, bit for bit
        self._count = np.zeros(n)

    def is_open(self, t: float | None) -> bool:
        """Whether the window is still open after a sample at ``t`` (``None``: before any sample)."""
        return t is None or t <= self.t0 + self.seconds

    def take(self, t: float, rows: ArrayLike, accel_body: ArrayLike, gyro_z: ArrayLike) -> bool:
        """The samples at ``t`` of robots ``rows``, if ``t`` is inside the window; whether it was.

        A robot without a gyro (``NaN``) reads no turn.
        """
        if not (self.seconds > 0 and self.is_open(t)):
            return False
        gyro = np.asarray(gyro_z, dtype=np.float64)
        self._sums[rows, :2] += accel_body
        self._sums[rows, 2] += np.where(np.isnan(gyro), 0.0, gyro)
        self._count[rows] += 1
        mean = self._sums[rows] / self._count[rows, None]
        self.accel_bias[rows], self.gyro_bias[rows] = mean[..., :2], mean[..., 2]
        return True


class LeaderEstimator:
    """Streaming estimator for one leader; see the module docstring.

    ``filters``: in the ``odometry`` mode, the bank whose rows its filters are, a host's shared
    one (:meth:`agents.hosting.FlockHost.estimator`); by default a bank of its own. Its config
    must be :data:`agents.odometry_fusion.GYRO_HEADING`.

    >>> est = LeaderEstimator(EstimatorConfig(mode="fused", calibrate_s=0.0))
    >>> est.push(0.1, [1.0, 0.0], math.pi / 2 / 0.1).round(12)  # turned 90° during the sample
    array([0., 1.])
    """

    def __init__(self, config: EstimatorConfig, t0: float = 0.0, filters: FusionBank | None = None) -> None:
        self.config = config
        self.t0 = t0
        self.heading = 0.0
        self.calibration = Calibration(1, t0, config.calibrate_s)
        self._last_t: float | None = None
        self._period = 0.0
        self.path = VerletStream()
        self.position = np.zeros(2)
        # Mode odometry: its rows NAV and OWN of a bank, started at its first odometry reading.
        self._fusion: FusionBank | None = None
        self.rows: NDArray[np.int64] | None = None
        """Its rows of its bank (:data:`NAV`, :data:`OWN`): ``None`` outside the ``odometry`` mode."""
        if config.mode == "odometry":
            if filters is not None and filters.config != GYRO_HEADING:
                raise ValueError(f"a leader's filters are GYRO_HEADING ones, got a bank of {filters.config}")
            self._fusion = FusionBank(config=GYRO_HEADING) if filters is None else filters
            self.rows = self._fusion.take(2)
            self._nav, self._own = self.rows[NAV : NAV + 1], self.rows[OWN : OWN + 1]
        self._started = False
        # On a host's bank a reading waits to be taken with every robot's (one call for all); on a
        # bank of its own, staging would only add a call to each reading.
        self._staging = filters is not None
        self._fused_velocity = np.zeros(2)

    def push_odometry(self, t: float, pose: ArrayLike, speed: float) -> None:
        """One reading of the robot's wheel odometry: its pose in its odometry frame and its speed.

        Only the ``odometry`` mode uses it (the increments since the previous
        reading go into the fusion); the others ignore it. On a host's bank both
        its rows take the reading staged (:meth:`agents.odometry_fusion.FusionBank.stage_reading`):
        the bank takes all its robots' readings of a tick in one call.
        """
        if self._fusion is None:
            return
        if not self._started:  # in the navigation frame: heading 0 where the robot faced at start
            reading = np.asarray(pose, dtype=np.float64).reshape(3)
            poses = np.array([(0.0, 0.0, 0.0), reading])
            speeds = np.full(2, float(speed))
            self._fusion.start(self.rows, poses, t, speeds, readings=[reading, reading])
            self._started = True
            return
        if self._staging:
            self._fusion.stage_reading(t, pose, self.rows)
        else:
            self._fusion.push_readings(t, [pose, pose], self.rows)

    def own_pose(self) -> NDArray[np.float64] | None:
        """Mode ``odometry``: the robot's own pose ``(x, y, θ)`` in its odometry frame, its wheels'
        travel along its gyro's heading; ``None`` in the other modes (and before any odometry)."""
        return self._fusion.poses(self._own)[0] if self._started else None

    def target(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(position, velocity)`` of the estimate in the navigation frame: what the stream should follow."""
        if self._started:
            x, y, _, vx, vy, *_ = self._fusion.estimates(self._nav)[0].tolist()
            return np.array([x, y]), np.array([vx, vy])
        _, position, velocity, _ = self.path.state()
        return position, velocity

    @property
    def last_sample(self) -> float | None:
        """When it took its last IMU sample (``None`` before the first)."""
        return self._last_t

    @property
    def calibrating(self) -> bool:
        """Whether the at-rest window is still open."""
        return self.calibration.is_open(self._last_t)

    @property
    def accel_bias(self) -> NDArray[np.float64]:
        """The accelerometer's ``(x, y)`` offset it calibrated at rest, m/s²."""
        return self.calibration.accel_bias[0]

    @property
    def gyro_bias(self) -> float:
        """The gyro's zero-rate offset it calibrated at rest, rad/s."""
        return float(self.calibration.gyro_bias[0])

    def push(self, t: float, accel_body: ArrayLike, gyro_z: float = math.nan) -> NDArray[np.float64]:
        """Take one IMU sample (mean acceleration and rate over the period ending at ``t``).

        Returns:
            The navigation-frame acceleration to encode, m/s².

        Raises:
            ValueError: if the fused mode gets no gyro reading.
        """
        a = np.asarray(accel_body, dtype=np.float64)
        period = t - (self._last_t if self._last_t is not None else self.t0)
        self._last_t, self._period = t, period
        if self.calibration.take(t, 0, a, gyro_z):
            nav = np.zeros(2)
        else:
            a = a - self.accel_bias
            if self._started and not math.isnan(gyro_z):
                self._fusion.push_imu(t, [a, a], np.full(2, gyro_z - self.gyro_bias), self.rows)
                _, _, self.heading, vx, vy, *_ = self._fusion.estimates(self._nav)[0].tolist()
                velocity = np.array([vx, vy])
                nav = (velocity - self._fused_velocity) / period if period > 0 else np.zeros(2)
                self._fused_velocity = velocity
            elif self.config.mode in ("fused", "odometry"):
                if math.isnan(gyro_z):
                    raise ValueError("the fused estimator needs a gyro; enable it or use mode 'paper'")
                self.heading += (gyro_z - self.gyro_bias) * period
                c, s = math.cos(self.heading), math.sin(self.heading)
                ax, ay = a.tolist()  # one sample: Python floats, not numpy scalars
                nav = np.array([c * ax - s * ay, s * ax + c * ay])
            else:
                nav = a
        self.position = self.path.push(t, nav)
        return nav

    def rebase(
        self,
        position: ArrayLike = (0.0, 0.0),
        heading: float = 0.0,
        velocity_body: ArrayLike | None = None,
        t: float | None = None,
        odometry_pose: ArrayLike | None = None,
    ) -> tuple[float | None, NDArray[np.float64], NDArray[np.float64]]:
        """Put the estimate at ``position``, facing ``heading``, keeping the robot's motion.

        A robot that takes over the lead mid-motion goes on with the
        formation's stream: it restarts its estimate from its pose in the
        stream's coordinates (what its odometry and the start layout say), so
        the drift its gyro and accelerometer gathered while it followed is
        gone. Its velocity is what its wheel odometry says (``velocity_body``)
        if it has one: the velocity it integrated from its own IMU while it
        followed (bumping into others, saturating) is far worse. The biases it
        calibrated at the start stay. ``t`` is when the pose and velocity were
        read (default: the last IMU sample); the estimate goes on from then.
        ``odometry_pose`` is the odometry's own reading then (the ``odometry``
        mode restarts its fusion there).

        Returns:
            ``(t, velocity, accel)`` in the stream's coordinates, for the stream's first keyframe.
        """
        last, _, velocity, accel = self.path.state()
        t = last if t is None else t
        c, s = math.cos(heading - self.heading), math.sin(heading - self.heading)
        turn = np.array([[c, -s], [s, c]])
        velocity, accel = turn @ velocity, turn @ accel
        if velocity_body is not None:
            # A Verlet stream fed mean accelerations carries, after each sample, the velocity half a
            # period back (``v − a·h/2``: the trapezoid of the sample means): keep that convention.
            c, s = math.cos(heading), math.sin(heading)
            vx, vy = (float(v) for v in velocity_body)
            half = 0.5 * self._period
            velocity = np.array([c * vx - s * vy - accel[0] * half, s * vx + c * vy - accel[1] * half])
        self.heading = float(heading)
        self.position = np.asarray(position, dtype=np.float64).reshape(2).copy()
        if t is not None:
            self.path.restore(t, self.position, velocity, accel)
        if self._fusion is not None and t is not None and odometry_pose is not None:
            speed = 0.0 if velocity_body is None else float(np.asarray(velocity_body, dtype=np.float64)[0])
            reading = np.asarray(odometry_pose, dtype=np.float64).reshape(3)
            if not self._started:  # no odometry read before: its own pose starts here too
                poses = [(*self.position, self.heading), reading]
                self._fusion.start(self.rows, poses, t, [speed, speed], readings=[reading] * 2)
                self._started = True
            else:
                pose = [(*self.position, self.heading)]
                self._fusion.start(self._nav, pose, t, [speed], readings=[reading])
            c, s = math.cos(heading), math.sin(heading)
            self._fused_velocity = np.array([c * speed, s * speed])
        return t, velocity, accel


class OwnPoses:
    """The own poses of robots that only follow, hosted on one computer, as rows of one filter bank.

    For each robot, what :meth:`LeaderEstimator.own_pose` is for one: its
    wheels' travel along its gyro's heading, calibrated at rest
    (:class:`Calibration`), in its odometry frame. A robot that never leads
    needs nothing else of an estimator, so a simulator hosting a hundred
    followers reads all their odometry in one call a tick (and their IMUs in
    one a sample) instead of a hundred; each row is what that robot's own
    estimator would hold, bit for bit.

    Args:
        n: robots, all booting at ``t0``.
        config: the swarm's estimator settings (the ``odometry`` mode).
    """

    def __init__(self, n: int, config: EstimatorConfig, t0: float = 0.0) -> None:
        self.n = n
        self.calibration = Calibration(n, t0, config.calibrate_s)
        self._bank: FusionBank | None = None  # from the first odometry reading
        self._last_t: float | None = None

    @property
    def calibrating(self) -> bool:
        """Whether their at-rest window is still open (they stand still until it closes)."""
        return self.calibration.is_open(self._last_t)

    def on_odometry(self, t: float, poses: ArrayLike, speeds: ArrayLike) -> None:
        """Every robot's odometry reading at ``t``: ``(n, 3)`` poses and ``(n,)`` forward speeds."""
        if self._bank is None:
            poses = np.asarray(poses, dtype=np.float64)
            self._bank = FusionBank(poses, t, speeds, config=GYRO_HEADING, readings=poses)
        else:
            self._bank.push_readings(t, poses)

    def on_imu(self, t: float, rows: ArrayLike, accel_body: ArrayLike, gyro_z: ArrayLike) -> None:
        """The IMU samples at ``t`` of robots ``rows``: ``(k, 2)`` mean accelerations, ``(k,)`` yaw rates."""
        self._last_t = t
        if self.calibration.take(t, rows, accel_body, gyro_z) or self._bank is None:
            return
        c = self.calibration
        self._bank.push_imu(t, accel_body - c.accel_bias[rows], gyro_z - c.gyro_bias[rows], rows)

    def poses(self) -> NDArray[np.float64] | None:
        """``(n, 3)`` where each thinks it is; ``None`` before their first odometry."""
        return None if self._bank is None else self._bank.poses()
