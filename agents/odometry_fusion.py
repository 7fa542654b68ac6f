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

**Many robots at once.** A :class:`FusionBank` holds the filters of any number
of robots as the rows of one table, and each push updates the rows it names
in one compiled loop (numba, :mod:`agents.fusion_kernels`; plain scalar
arithmetic, one robot at a time, as on paper). A robot's brain takes its rows
(:meth:`FusionBank.take`) of a bank of its own, or, hosted on a computer with
others, of its host's (:class:`agents.hosting.FlockHost`); a brain that reads
its odometry stages the reading (:meth:`FusionBank.stage_reading`), and the
bank takes every robot's staged reading in one call before anything changes a
row or reads a staged one. Rows never mix, so a row holds the same bits whichever bank it
is in and whenever its reading is taken.

Example: a robot on a circle of 1 m at 0.5 m/s, odometry at 20 Hz, gyro at 10 Hz:

    >>> fusion = FusionBank([(0.0, 0.0, 0.0)], speed0=[0.5])
    >>> for k in range(1, 201):
    ...     t = k * 0.05
    ...     fusion.push_odometry(t, [0.5 * 0.05], [0.5 * 0.05])
    ...     if k % 2 == 0:
    ...         turn = 0.5 * 0.1  # the mean acceleration over 0.1 s, in the body frame at its end
    ...         fusion.push_imu(t, [[0.5 * (1 - math.cos(turn)) / 0.1, 0.5 * math.sin(turn) / 0.1]], [0.5])
    >>> s = fusion.state(0)
    >>> [round(v, 9) for v in (s.x, s.y, s.theta, s.speed)]  # 10 s: 5 rad round the circle
    [-0.958924275, 0.716337815, 5.0, 0.5]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comms import checks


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


def load_kernels() -> None:
    """Load the filter's compiled loops now (on a fresh install, compile them: seconds), not at a
    robot's first odometry reading: a process paced by the wall clock (``swarm agent``) calls it
    before its clock starts, so that its robot answers from the first tick."""
    from agents import fusion_kernels  # noqa: F401  (numba: imported here, not with the brains)


class FusionBank:
    """The complementary filters of ``n`` wheeled robots, one row each; see the module docstring.

    Every method takes ``rows``, the robots it concerns (default: all), and
    per-row inputs in that order; the maths of each row is that of one robot
    alone, whatever else the bank holds.

    Rows can be added (:meth:`take`: a seat for one robot's filters, not started until
    :meth:`start`), and raw odometry readings staged (:meth:`stage_reading`): a computer hosting
    a thousand brains that each read their odometry robot by robot takes all their readings in
    one compiled call, not a thousand. Every other method takes what is staged first (a read, if
    it reads a row with a reading staged: :meth:`estimates`).

    Args:
        poses0: ``(n, 3)`` each row's ``(x, y, theta)`` at ``t0`` (empty: no rows yet).
        t0: when both sensor streams start, s.
        speed0: ``(n,)`` forward speeds at ``t0``, m/s (default 0).
        yaw_rate0: ``(n,)`` yaw rates at ``t0``, rad/s: carry the heading until the first sample.
        config: the filter's time constants, shared by every row.
        readings: ``(n, 3)`` the raw odometry readings at ``t0``, for :meth:`push_readings`.
    """

    def __init__(
        self,
        poses0: ArrayLike = (),
        t0: float = 0.0,
        speed0: ArrayLike | None = None,
        yaw_rate0: ArrayLike | None = None,
        config: FusionConfig | None = None,
        readings: ArrayLike | None = None,
    ) -> None:
        poses = np.asarray(poses0, dtype=np.float64)
        if poses.size == 0:
            poses = poses.reshape(0, 3)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise ValueError(f"poses0 must be rows of three numbers (x, y, theta), got {poses0!r}")
        from agents import fusion_kernels  # numba, loaded when a robot first fuses, not with the brains

        self._k = fusion_kernels
        self.config = FusionConfig() if config is None else config
        cfg = self.config
        self._gains = (
            math.nan if cfg.heading_tau is None else float(cfg.heading_tau),
            float(cfg.speed_tau),
            cfg.estimate_gyro_bias,
            cfg.estimate_accel_bias,
        )
        self.n = 0
        # Room for rows to come (it doubles as seats are taken), and the readings staged: each row's
        # time (NaN: none) and pose, and the rows staged, in order, ``_order[:_count[0]]``.
        self._room = np.full((0, fusion_kernels.COLUMNS), math.nan)
        self._room_t, self._room_pose = np.full(0, math.nan), np.empty((0, 3))
        self._order, self._count = np.empty(0, dtype=np.int64), np.zeros(1, dtype=np.int64)
        self.start(self.take(len(poses)), poses, t0, speed0, yaw_rate0, readings)

    def take(self, k: int) -> NDArray[np.int64]:
        """``k`` new rows, ``NaN`` until :meth:`start`: one robot's seat on the bank.

        A brain takes its rows once and keeps them (a robot that reboots has a new brain, which
        takes new ones: the old brain's stay as it left them, a few hundred bytes a reboot).
        """
        self.flush()  # the staged rows are taken before the staging arrays move
        rows = np.arange(self.n, self.n + k, dtype=np.int64)
        self.n += k
        room = len(self._room)
        if self.n > room:
            room = max(self.n, 2 * room)
            table = np.full((room, self._k.COLUMNS), math.nan)
            table[: len(self._room)] = self._room
            self._room, self._room_t, self._room_pose = table, np.full(room, math.nan), np.empty((room, 3))
            self._order = np.empty(room, dtype=np.int64)
        self._table = self._room[: self.n]
        self._staged_t, self._staged_pose = self._room_t[: self.n], self._room_pose[: self.n]
        self._all = np.arange(self.n, dtype=np.int64)
        return rows

    @property
    def table(self) -> NDArray[np.float64]:
        """``(n, COLUMNS)`` every row's state (:mod:`agents.fusion_kernels`), staged readings taken."""
        self.flush()
        return self._table

    def started(self, rows: ArrayLike | None = None) -> NDArray[np.bool_]:
        """``(k,)`` whether each row has been started (:meth:`start`); rows :meth:`take` just gave are not."""
        return ~np.isnan(self._table[self._rows(rows), self._k.T])

    def start(
        self,
        rows: ArrayLike | None,
        poses: ArrayLike,
        t0: float,
        speed0: ArrayLike | None = None,
        yaw_rate0: ArrayLike | None = None,
        readings: ArrayLike | None = None,
    ) -> None:
        """(Re)start ``rows`` at ``poses`` ``(k, 3)`` at ``t0``, with their speeds and yaw rates then.

        ``readings`` ``(k, 3)``: the raw odometry readings at ``t0`` that
        :meth:`push_readings` measures the next travel from.
        """
        self.flush()
        rows = self._rows(rows)
        if len(rows) and (rows.min() < 0 or rows.max() >= self.n):
            raise ValueError(f"rows must be in 0..{self.n - 1}, got {rows.tolist()}")
        k = len(rows)
        poses = np.asarray(poses, dtype=np.float64).reshape(k, 3)
        t0 = checks.number("t0", t0)
        speed = np.zeros(k) if speed0 is None else np.asarray(speed0, dtype=np.float64).reshape(k)
        rate = np.zeros(k) if yaw_rate0 is None else np.asarray(yaw_rate0, dtype=np.float64).reshape(k)
        for name, values in (("poses", poses), ("speed0", speed), ("yaw_rate0", rate)):
            if not np.all(np.isfinite(values)):
                raise ValueError(f"{name} must be finite numbers, got {values!r}")
        s, c = self._table, self._k
        s[rows] = 0.0
        s[rows, c.T] = s[rows, c.T_IMU] = s[rows, c.T_ODO] = t0
        s[rows, c.X], s[rows, c.Y] = poses[:, 0], poses[:, 1]
        s[rows, c.THETA] = s[rows, c.THETA_AT_ODO] = s[rows, c.THETA_ODO] = poses[:, 2]
        s[rows, c.OMEGA], s[rows, c.SPEED] = rate, speed
        s[rows, c.GYRO] = math.nan
        s[rows, c.READ_T] = t0 if readings is not None else math.inf
        if readings is not None:
            s[np.ix_(rows, [c.READ_X, c.READ_Y, c.READ_TH])] = np.asarray(readings, dtype=np.float64).reshape(
                k, 3
            )

    def push_imu(
        self, t: float, accel_body: ArrayLike, gyro_z: ArrayLike, rows: ArrayLike | None = None
    ) -> None:
        """IMU samples at ``t``: each row's mean body-frame acceleration ``(ax, ay)`` and yaw rate since
        its previous one.

        The gyro's turn over the sample period replaces the heading carried
        forward since the previous sample. The speed follows exactly from the mean
        acceleration: with ``Δθ`` the period's turn, the forward speed at the end is
        ``ax·T + v_start·cos Δθ`` (``ay`` is not used: a wheeled robot does not slide).
        """
        self.flush()
        rows = self._rows(rows)
        readings = np.empty((len(rows), 3))
        readings[:, :2] = np.asarray(accel_body, dtype=np.float64).reshape(len(rows), 2)
        readings[:, 2] = np.asarray(gyro_z, dtype=np.float64).reshape(len(rows))
        self._check(self._k.push_imu(self._table, rows, float(t), readings), rows, t, "an IMU sample")

    def push_odometry(
        self, t: float, d_forward: ArrayLike, d_theta: ArrayLike | None = None, rows: ArrayLike | None = None
    ) -> None:
        """Odometry increments at ``t``: each row's forward travel and (optionally) heading change since
        its previous one.

        Without ``d_theta`` (a car with no steering sensor, say) the heading is the
        gyro's alone for this interval.
        """
        self.flush()
        rows = self._rows(rows)
        increments = np.zeros((len(rows), 2))
        increments[:, 0] = np.asarray(d_forward, dtype=np.float64).reshape(len(rows))
        if d_theta is not None:
            increments[:, 1] = np.asarray(d_theta, dtype=np.float64).reshape(len(rows))
        refused = self._k.push_odometry(
            self._table, rows, float(t), increments, d_theta is not None, *self._gains
        )
        self._check(refused, rows, t, "an odometry increment")

    def push_readings(self, t: float, poses: ArrayLike, rows: ArrayLike | None = None) -> None:
        """Raw wheel-odometry readings ``(k, 3)`` at ``t``, each in its own odometry frame.

        The travel since a row's previous reading, along the mean of the two
        headings, and the heading change go in as :meth:`push_odometry` would take
        them. A reading no later than the row's previous one is no news and is
        skipped; a row started without a reading (:meth:`start`) takes none.
        """
        self.flush()
        rows = self._rows(rows)
        poses = np.asarray(poses, dtype=np.float64).reshape(len(rows), 3)
        self._check(
            self._k.push_readings(self._table, rows, float(t), poses, *self._gains),
            rows,
            t,
            "an odometry reading",
        )

    def stage_reading(self, t: float, pose: ArrayLike, rows: ArrayLike | None = None) -> None:
        """One robot's raw wheel-odometry reading ``(x, y, θ)`` at ``t`` for ``rows``, taken as
        :meth:`push_readings` would take it, but later: by :meth:`flush`.

        Cheap, so that a computer hosting many brains that each read their odometry robot by robot
        (:class:`agents.robot.RobotAgent`) pays one compiled call for all of them. Every method that
        changes a row flushes first, so does a read of a staged row and a second reading for a row
        already staged, so each row takes what it is pushed in the order it is pushed: its numbers
        are those of an immediate push. A reading that is not finite is refused here; one that goes
        back in time, when flushed.
        """
        pose = np.asarray(pose, dtype=np.float64)
        if pose.shape != (3,):
            raise ValueError(f"a reading is three numbers (x, y, theta), got {pose!r}")
        rows = self._rows(rows)
        k, t = self._k, float(t)
        refused = k.stage_reading(self._staged_t, self._staged_pose, self._order, self._count, rows, t, pose)
        if refused >= 0 and refused % 8 == k.STAGED:
            self.flush()
            refused = k.stage_reading(
                self._staged_t, self._staged_pose, self._order, self._count, rows, t, pose
            )
        self._check(refused, rows, t, "an odometry reading")

    def flush(self) -> None:
        """Take every staged reading (:meth:`stage_reading`): the rows staged at one time in one
        :meth:`push_readings` call, the times in order (a simulator's robots read their odometry at
        one time a tick)."""
        count = int(self._count[0])
        if not count:
            return
        rows = self._order[:count].copy()
        times, poses = self._staged_t[rows], self._staged_pose[rows]
        self._staged_t[rows] = math.nan
        self._count[0] = 0
        moments = sorted(set(times.tolist()))  # one, as a rule: a set of floats costs less than np.unique
        for t in moments:
            these, read = (rows, poses) if len(moments) == 1 else (rows[times == t], poses[times == t])
            refused = self._k.push_readings(self._table, these, t, read, *self._gains)
            self._check(refused, these, t, "an odometry reading")

    def estimates(self, rows: ArrayLike | None = None) -> NDArray[np.float64]:
        """``(k, 7)`` each row's ``x, y, θ, vx, vy, speed, yaw rate`` at its latest push (the position
        carried forward from its latest odometry).

        If any of ``rows`` has a reading staged, every staged reading is taken first; rows with none
        are read as they are, since no other row's reading changes them (so a brain reading its own
        pose while others' readings are staged costs no flush, and theirs are still taken together).
        """
        rows = self._rows(rows)
        if self._count[0] and self._k.any_staged(self._staged_t, rows):
            self.flush()
        out = np.empty((len(rows), 7))
        self._check(self._k.estimates(self._table, rows, out), rows, None, "an estimate")
        return out

    def poses(self, rows: ArrayLike | None = None) -> NDArray[np.float64]:
        """``(k, 3)`` each row's ``(x, y, θ)`` at its latest push."""
        return self.estimates(rows)[:, :3]

    def state(self, row: int) -> FusionState:
        """Row ``row``'s estimate at its latest push."""
        x, y, theta, vx, vy, speed, rate = self.estimates([row])[0].tolist()
        s, c = self.table[row], self._k
        return FusionState(
            float(s[c.T]), x, y, theta, vx, vy, speed, rate, float(s[c.GYRO_BIAS]), float(s[c.ACCEL_BIAS])
        )

    def _rows(self, rows: ArrayLike | None) -> NDArray[np.int64]:
        """``rows`` as the kernels take them (which refuse a row the bank does not have): a brain's own
        rows (:meth:`take`) as they are, a scalar or a nested list flattened."""
        if rows is None:
            return self._all
        rows = np.asarray(rows, dtype=np.int64)
        return rows if rows.ndim == 1 else rows.reshape(-1)

    def _check(self, refused: int, rows: NDArray[np.int64], t: float | None, what: str) -> None:
        if refused >= 0:
            row, when = int(rows[refused // 8]), "" if t is None else f" at {t}"
            raise ValueError(f"{what}{when} for row {row} refused: {self._k.REASONS[refused % 8]}")
