"""Wheel odometry on every wheeled robot: encoders, slip and miscalibration, all robots at once.

A robot that counts its wheels' turns knows where it is only as well as its
encoders, its floor and its own idea of its geometry. Three kinds of error are
modelled, after Borenstein & Feng's classification of odometry errors
(*Measurement and correction of systematic odometry errors in mobile robots*,
IEEE Trans. Robotics and Automation 12(6):869–880, 1996, the UMBmark paper):

* **resolution**: an incremental encoder counts whole ticks of its wheel's turn;
  the count is kept over the whole run, so quantisation never accumulates, it
  only delays (one tick of a TurtleBot3 wheel is 2π·33 mm / 4096 = 0.051 mm);
* **slip** (non-systematic): each wheel's ground travel differs from its rolling
  by a zero-mean error whose *variance grows with the distance the wheel
  travels*, ``σ² = k·|Δs|``, the model of Chong & Kleeman (*Accurate odometry
  and error modelling for a mobile robot*, ICRA 1997);
* **systematic**: the wheels' real diameters are not the nominal one and not
  equal to each other (UMBmark's ``E_d = D_R/D_L``, plus an overall scale
  ``E_s``), and the real track width is not the one the odometry assumes
  (``E_b = b_actual/b_nominal``).

A car-like (Ackermann) robot carries one encoder on its driven rear axle (the
mean travel of the rear wheels, as a drive-shaft or motor encoder sees it
through the differential) and an absolute steering-angle sensor with a
resolution, white noise and a constant bias; its odometry turns by
``d·tan(steer)/wheelbase`` with its nominal wheelbase (``E_L`` = actual/nominal).

The two presets (numbers and sources in ``docs/sensing.md``):

* ``perfect``: no error of any kind. Its pose is, bit for bit, the true twists
  integrated with :func:`swarm.sim.kinematics.unicycle_step` from the same
  start pose, and its velocity the true one: every error term is an exact zero
  added to the true increment.
* ``typical``: a TurtleBot3-class robot before calibration: 4096-tick encoders
  (the Dynamixel XL430's 12-bit encoder; ROBOTIS' firmware converts one tick as
  0.087890625° = 360°/4096) on 33 mm wheels, ``E_d = 1.001``, ``E_b = 1.01``
  (errors of the size UMBmark finds before calibration: on its 4 m square that
  is a few hundred millimetres, see ``tests/test_odometry.py``), slip
  ``k = 1e-6 m`` (1 mm σ per metre of wheel travel, our assumption), and for a
  car a 12-bit steering encoder with 0.1° noise and a 0.5° bias (our assumption).

Input each step is the twist the *wheels* delivered, ``(v, omega)`` per robot
over ``dt`` (what :meth:`swarm.sim.kinematics.Fleet.step` returns), plus the
cars' steering angles (:attr:`~swarm.sim.kinematics.Fleet.steer`; derived from the
twist when not given). A body pushed by a collision moves without its wheels
turning: odometry does not see it, and the difference from the world's truth is
real. All randomness comes from the ``numpy.random.Generator`` handed in.

Example: a perfect odometer and the kinematic integration agree exactly:

    >>> from swarm.sim.kinematics import unicycle_step
    >>> odo = WheelOdometry(OdometryConfig.perfect(), np.random.default_rng(0),
    ...                     is_ackermann=[False], track_width=[0.16], wheelbase=[np.nan])
    >>> truth = np.zeros((1, 3))
    >>> for _ in range(100):
    ...     reading = odo.step([0.2], [0.5], dt=0.05)
    ...     truth = unicycle_step(truth, np.array([0.2]), np.array([0.5]), 0.05)
    >>> bool(np.array_equal(reading.pose, truth))
    True
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comms import checks
from swarm.sim.kinematics import STEER_HOLD_SPEED, Fleet

if TYPE_CHECKING:
    from swarm.sim.world import World

FloatArray = NDArray[np.float64]

PRESETS = ("perfect", "typical")
"""The names :meth:`OdometryConfig.preset` knows."""


@dataclass(frozen=True)
class OdometryConfig:
    """One robot's odometry: its encoders and its errors; the defaults are the ``typical`` preset.

    Lengths in metres, angles in radians. A diff-drive robot uses the wheel and
    track fields, a car the wheel (its rear axle), wheelbase and steering fields.

    Attributes:
        ticks_per_rev: encoder ticks per wheel revolution; ``None`` for an ideal
            (continuous) encoder. 4096: the TurtleBot3's Dynamixel XL430.
        wheel_radius: nominal wheel radius the odometry assumes (33 mm, TurtleBot3).
        diameter_ratio: ``E_d``, actual right over actual left wheel diameter (diff drive).
        scale: ``E_s``, mean actual wheel diameter over the nominal one.
        track_ratio: ``E_b``, actual over nominal track width (diff drive).
        wheelbase_ratio: ``E_L``, actual over nominal wheelbase (car).
        slip_variance: ``k`` in ``σ² = k·|Δs|``, m: slip variance per metre of wheel travel.
        steer_ticks_per_rev: steering sensor counts per revolution (absolute); ``None``: continuous.
        steer_noise: white noise σ of each steering reading.
        steer_bias: constant offset of the steering reading.
    """

    ticks_per_rev: int | None = 4096
    wheel_radius: float = 0.033
    diameter_ratio: float = 1.001
    scale: float = 1.0
    track_ratio: float = 1.01
    wheelbase_ratio: float = 1.0
    slip_variance: float = 1e-6
    steer_ticks_per_rev: int | None = 4096
    steer_noise: float = math.radians(0.1)
    steer_bias: float = math.radians(0.5)

    def __post_init__(self) -> None:
        for name in ("ticks_per_rev", "steer_ticks_per_rev"):
            if getattr(self, name) is not None:
                checks.whole(name, getattr(self, name), least=1)
        for name in ("wheel_radius", "diameter_ratio", "scale", "track_ratio", "wheelbase_ratio"):
            checks.positive(name, getattr(self, name))
        checks.nonnegative("slip_variance", self.slip_variance)
        checks.nonnegative("steer_noise", self.steer_noise)
        checks.number("steer_bias", self.steer_bias)

    @classmethod
    def typical(cls, **changes: object) -> OdometryConfig:
        """A TurtleBot3-class robot before calibration (the defaults), with optional changes."""
        return cls(**changes)

    @classmethod
    def perfect(cls, **changes: object) -> OdometryConfig:
        """No error at all: continuous encoders, exact geometry, no slip, no steering error."""
        exact = {
            "ticks_per_rev": None,
            "diameter_ratio": 1.0,
            "scale": 1.0,
            "track_ratio": 1.0,
            "wheelbase_ratio": 1.0,
            "slip_variance": 0.0,
            "steer_ticks_per_rev": None,
            "steer_noise": 0.0,
            "steer_bias": 0.0,
        }
        return cls(**{**exact, **changes})

    @classmethod
    def preset(cls, name: str, **changes: object) -> OdometryConfig:
        """The preset called ``name`` (one of :data:`PRESETS`), with optional changes."""
        if name not in PRESETS:
            raise ValueError(f"odometry preset must be one of {', '.join(PRESETS)}, got {name!r}")
        return cls.perfect(**changes) if name == "perfect" else cls.typical(**changes)

    @property
    def tick(self) -> float:
        """Ground travel of one encoder tick on a nominal wheel, m (0 for an ideal encoder)."""
        return 0.0 if self.ticks_per_rev is None else 2.0 * math.pi * self.wheel_radius / self.ticks_per_rev

    @property
    def steer_lsb(self) -> float:
        """One count of the steering sensor, rad (0 for a continuous one)."""
        return 0.0 if self.steer_ticks_per_rev is None else 2.0 * math.pi / self.steer_ticks_per_rev


@dataclass(frozen=True)
class OdometryReading:
    """What every robot's odometry says after one :meth:`WheelOdometry.step`; arrays of ``n`` rows.

    Attributes:
        pose: ``(n, 3)`` dead-reckoned ``(x, y, theta)`` in each robot's odometry frame
            (its start pose); theta is not wrapped.
        speed: ``(n,)`` forward speed estimate over the step, m/s.
        yaw_rate: ``(n,)`` yaw-rate estimate over the step, rad/s.
        d_forward: ``(n,)`` measured forward travel this step, m.
        d_theta: ``(n,)`` measured heading change this step, rad.
        steer: ``(n,)`` the steering sensor's reading, rad; NaN for diff drives.
    """

    pose: FloatArray
    speed: FloatArray
    yaw_rate: FloatArray
    d_forward: FloatArray
    d_theta: FloatArray
    steer: FloatArray


class WheelOdometry:
    """The odometry of ``n`` wheeled robots, diff drives and cars mixed, stepped together.

    Each robot has its own :class:`OdometryConfig` (or one for all) and its true
    geometry: the track width of a diff drive, the wheelbase of a car (``nan``
    where it does not apply, as :class:`~swarm.sim.kinematics.Fleet` keeps them).
    The odometry believes the nominal geometry, ``true / E_b`` and ``true / E_L``.

    Random draws, from ``rng`` only: one ``(n, 2)`` standard normal block per
    step, in robot order (diff drive: left and right wheel slip; car: rear slip
    and steering noise). Same seed, same calls: same readings.

    Args:
        configs: one configuration for all robots, or one per robot.
        rng: the run's generator.
        is_ackermann: ``(n,)`` ``True`` for car-like robots.
        track_width: ``(n,)`` true track width of each diff drive, m.
        wheelbase: ``(n,)`` true wheelbase of each car, m.
        start_poses: ``(n, 3)`` where each odometry frame starts; zeros if omitted.
    """

    def __init__(
        self,
        configs: OdometryConfig | Sequence[OdometryConfig],
        rng: np.random.Generator,
        *,
        is_ackermann: ArrayLike,
        track_width: ArrayLike,
        wheelbase: ArrayLike,
        start_poses: ArrayLike | None = None,
    ) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        car = np.asarray(is_ackermann)
        if car.ndim != 1 or car.size < 1 or car.dtype != bool:
            raise ValueError(f"is_ackermann must be a non-empty 1-d boolean array, got {car!r}")
        n = car.size
        configs = [configs] * n if isinstance(configs, OdometryConfig) else list(configs)
        if len(configs) != n:
            raise ValueError(f"need one OdometryConfig per robot: {n} robots, {len(configs)} configs")
        if not all(isinstance(c, OdometryConfig) for c in configs):
            raise TypeError("configs must be OdometryConfig instances")
        from swarm.sim.kernels import odometry_step  # numba only where sensors are simulated (kinematics)

        self._step = odometry_step
        self.n = n
        self.configs = tuple(configs)
        self.is_ackermann = car.copy()
        self._rng = rng
        track = _array(track_width, (n,), "track_width", finite=False)
        base = _array(wheelbase, (n,), "wheelbase", finite=False)
        for name, values in (("track_width", track[~car]), ("wheelbase", base[car])):
            if not (np.all(np.isfinite(values)) and np.all(values > 0)):
                raise ValueError(f"{name} must be positive and finite for every robot of its kind")

        def column(attr: str) -> FloatArray:
            return np.array([float(getattr(config, attr)) for config in configs], dtype=np.float64)

        # From ground travel to what a nominal wheel reads, r_nominal / r_actual: a diff drive's
        # left and right wheels; a car's rear axle in the left's.
        e_d, e_s = column("diameter_ratio"), column("scale")
        gain = np.where(
            car[:, None],
            np.column_stack([1.0 / e_s, np.full(n, np.nan)]),
            np.column_stack([(e_d + 1.0) / (2.0 * e_s), (e_d + 1.0) / (2.0 * e_s * e_d)]),
        )
        # Each robot's true geometry and errors, a row each, in the kernel's columns (kernels.TRACK …
        # STEER_BIAS; what does not apply to its kind is unused).
        self._model = np.column_stack(
            [
                track,
                column("track_ratio"),
                base,
                column("wheelbase_ratio"),
                gain,
                column("slip_variance"),
                column("tick"),
                column("steer_lsb"),
                column("steer_noise"),
                column("steer_bias"),
            ]
        )
        self._travel = np.zeros((n, 2))  # what each encoder has turned, in nominal metres
        self._true_steer = np.zeros(n)  # held while a car is too slow to infer its steering
        self.reset(start_poses)

    @classmethod
    def for_fleet(
        cls,
        fleet: Fleet,
        configs: OdometryConfig | Sequence[OdometryConfig],
        rng: np.random.Generator,
        start_poses: ArrayLike | None = None,
    ) -> WheelOdometry:
        """The odometry of the robots of ``fleet``, with their kinds and true geometry."""
        return cls(
            configs,
            rng,
            is_ackermann=fleet.is_ackermann,
            track_width=fleet.track_width,
            wheelbase=fleet.wheelbase,
            start_poses=start_poses,
        )

    @property
    def pose(self) -> FloatArray:
        """``(n, 3)`` the current dead-reckoned poses; a copy."""
        return self._pose.copy()

    def reset(self, start_poses: ArrayLike | None = None) -> None:
        """Start every odometry frame again at ``start_poses`` (``(n, 3)``; zeros if omitted).

        The encoders keep their counts (as real ones do); only the integration restarts.
        """
        if start_poses is None:
            self._pose = np.zeros((self.n, 3))
        else:
            self._pose = _array(start_poses, (self.n, 3), "start_poses").copy()

    def step(
        self, v: ArrayLike, omega: ArrayLike, dt: float, steer: ArrayLike | None = None
    ) -> OdometryReading:
        """Advance every odometry by one step of the true wheel twist ``(v, omega)`` held for ``dt``.

        Args:
            v: ``(n,)`` forward speed each robot's wheels delivered, m/s (at a car's rear axle).
            omega: ``(n,)`` yaw rate, rad/s.
            dt: step length, s.
            steer: ``(n,)`` the cars' true steering angles, rad (ignored for diff drives);
                if omitted, ``atan(wheelbase·omega/v)``, held while ``|v| ≤``
                :data:`~swarm.sim.kinematics.STEER_HOLD_SPEED`.

        Every measured increment is the true one plus an error term that is an exact
        zero when the configuration has no error, so the ``perfect`` preset reproduces
        the truth bit for bit.
        """
        if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive and finite, got {dt!r}")
        v = _array(v, (self.n,), "v", finite=False)  # finite: the kernel checks
        omega = _array(omega, (self.n,), "omega", finite=False)
        given = steer is not None
        steer = _array(steer, (self.n,), "steer", finite=False) if given else self._true_steer
        z = self._rng.standard_normal((self.n, 2))
        readings = np.empty((5, self.n))  # rows: kernels.SPEED … STEER, one allocation
        self._step(
            float(dt),
            STEER_HOLD_SPEED,
            v,
            omega,
            z,
            given,
            steer,
            self.is_ackermann,
            self._model,
            self._travel,
            self._true_steer,
            self._pose,
            readings,
        )
        speed, yaw_rate, d_forward, d_theta, measured_steer = readings
        return OdometryReading(
            pose=self._pose.copy(),
            speed=speed,
            yaw_rate=yaw_rate,
            d_forward=d_forward,
            d_theta=d_theta,
            steer=measured_steer,
        )


def umbmark(cw: ArrayLike, ccw: ArrayLike) -> float:
    """UMBmark's measure of systematic odometry error, ``E_max,syst``, from return-position errors.

    ``cw`` and ``ccw`` are ``(k, 2)`` errors ``(x, y)`` at the end of ``k`` runs each
    of the clockwise and counter-clockwise square; the measure is the larger distance
    of the two clusters' centres of gravity from the origin (Borenstein & Feng 1996).

    >>> umbmark([[0.3, 0.1], [0.3, -0.1]], [[0.0, -0.2], [0.0, -0.2]])
    0.3
    """
    centres = [np.mean(np.asarray(e, dtype=np.float64).reshape(-1, 2), axis=0) for e in (cw, ccw)]
    return float(max(np.hypot(*c) for c in centres))


def _array(x: ArrayLike, shape: tuple[int, ...], name: str, finite: bool = True) -> FloatArray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if finite and not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite")
    return a


class OdometryReadout:
    """Every robot's odometry as its brain reads it, in ``swarm run`` and ``swarm world`` alike.

    With no ``model`` (the ``perfect`` preset) it is the world's truth, read as
    it stands; with a :class:`WheelOdometry` it is what the model dead-reckons
    from the twist the wheels delivered (:attr:`World.drive_twist`), stepped
    once per physics step (:meth:`step`).
    """

    def __init__(self, world: World, model: WheelOdometry | None = None) -> None:
        from swarm.sim.kernels import body_velocities  # numba only where sensors are simulated

        self._body_velocities = body_velocities
        self.world = world
        self.model = model
        self._reading: OdometryReading | None = None

    def step(self) -> None:
        """After a physics step: the model takes the wheels' twist (the truth needs nothing)."""
        if self.model is not None:
            twist = self.world.drive_twist
            self._reading = self.model.step(twist[:, 0], twist[:, 1], self.world.dt)

    def poses(self) -> FloatArray:
        """``(n, 3)`` every robot's pose as its odometry says (the world's own array when perfect)."""
        if self.model is None:
            return self.world.pose
        return self.model.pose if self._reading is None else self._reading.pose

    def body_velocity(self) -> FloatArray:
        """``(n, 2)`` every robot's velocity in its body frame, ``(forward, left)``, as its odometry says."""
        if self.model is not None:  # the odometry's speed forward, nothing sideways
            out = np.zeros((self.model.n, 2))
            if self._reading is not None:
                out[:, 0] = self._reading.speed
            return out
        out = np.empty((self.world.n, 2))
        self._body_velocities(self.world.pose, self.world.velocity, out)
        return out

    def yaw_rate(self) -> FloatArray:
        """``(n,)`` every robot's yaw rate as its odometry says."""
        if self.model is None:
            return self.world.velocity[:, 2]
        return np.zeros(self.model.n) if self._reading is None else self._reading.yaw_rate
