"""An MPU-6050-like IMU on every robot: body-frame acceleration and z rate, all robots at once.

A leader only knows its own motion through this sensor, so the sensor is modelled
from the part's datasheet rather than idealised. Figures used, from the
*MPU-6000 and MPU-6050 Product Specification*, revision 3.4 (InvenSense, 2013):

================================  =====================  ===========================
quantity                          datasheet              here (SI)
================================  =====================  ===========================
accel full scale (AFS_SEL=0)      ±2 g, 16384 LSB/g      ±19.61 m/s², 16-bit
accel zero-g tolerance X, Y       ±50 mg (§6.2)          3σ → σ = 0.163 m/s²
accel noise density               400 µg/√Hz (§6.2)      3.92e-3 m/s²/√Hz
gyro full scale (FS_SEL=0)        ±250 °/s, 131 LSB/°/s  ±4.363 rad/s, 16-bit
gyro initial zero-rate tolerance  ±20 °/s (§6.1)         3σ → σ = 0.116 rad/s
gyro rate noise density           0.005 °/s/√Hz (§6.1)   8.73e-5 rad/s/√Hz
================================  =====================  ===========================

The white noise per sample is ``density · √bandwidth``. The default bandwidth is
half the sample rate, because a sample here is the *mean* over one sample period
(what a digitally low-passed sensor reports; the part's filter goes down to
5 Hz, §6.1/§6.2), and a boxcar average over ``T`` has
an equivalent noise bandwidth of exactly ``1/(2T)``. At the paper's 10 Hz that is
σ = 8.77e-3 m/s² (0.89 mg, 14.7 LSB) per accel axis and σ = 1.95e-4 rad/s
(0.011 °/s, 1.5 LSB) for the gyro. (The datasheet's own check: 0.005 °/s/√Hz over
its 100 Hz filter gives the 0.05 °/s "total RMS noise" of §6.1.)

The datasheet gives no bias drift, so the bias random walks are **our
assumption**: 2e-4 m/s²/√s (about 0.2 mg after 100 s) and 0.002 °/s/√s (about
0.02 °/s after 100 s), both small next to the initial tolerances.

Not modelled: cross-axis sensitivity, scale-factor error, temperature drift, the
z accelerometer (the world is planar) and lever-arm effects (the sensor sits at
the robot's centre).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.eightstar import STANDARD_GRAVITY as G

_EPS = 1e-9
"""Seconds of slack when comparing a step time with a sample time (sums of dt round)."""

NOISE_TERMS = (
    "accel_noise_density",
    "accel_bias_tolerance",
    "accel_bias_walk",
    "gyro_noise_density",
    "gyro_bias_tolerance",
    "gyro_bias_walk",
)
"""The :class:`ImuConfig` fields that are noise and bias (0 in a perfect part)."""


@dataclass(frozen=True)
class ImuConfig:
    """One IMU's configuration; the defaults are the MPU-6050 datasheet at the paper's 10 Hz.

    All quantities are SI (m/s², rad/s, seconds, Hz); the datasheet units they
    come from are in the module docstring.

    Attributes:
        rate_hz: output data rate (10 Hz in the reference paper).
        bandwidth_hz: equivalent noise bandwidth of the digital low-pass filter;
            ``None`` means ``rate_hz / 2``, that of a mean over one sample period.
        accel_range: accelerometer full scale, saturating (2 g).
        accel_bits: accelerometer ADC word (16): one LSB is ``2·accel_range / 2**bits``.
        accel_noise_density: white noise density per axis, m/s²/√Hz (400 µg/√Hz).
        accel_bias_tolerance: ± bound on the constant per-axis bias drawn at start (50 mg).
        accel_bias_walk: bias random walk, m/s²/√s (our assumption; not in the datasheet).
        gyro_enabled: whether the z gyro is read; disabled samples are NaN.
        gyro_range: gyro full scale, saturating (250 °/s).
        gyro_bits: gyro ADC word (16).
        gyro_noise_density: rate noise density, rad/s/√Hz (0.005 °/s/√Hz).
        gyro_bias_tolerance: ± bound on the zero-rate offset drawn at start (20 °/s).
        gyro_bias_walk: zero-rate offset random walk, rad/s/√s (our assumption).
        tolerance_sigmas: how many σ the tolerances are (3: 99.7 % of parts inside).
        quantise: round to whole LSBs (saturation applies either way).
    """

    rate_hz: float = 10.0
    bandwidth_hz: float | None = None
    accel_range: float = 2.0 * G
    accel_bits: int = 16
    accel_noise_density: float = 400e-6 * G
    accel_bias_tolerance: float = 50e-3 * G
    accel_bias_walk: float = 2e-4
    gyro_enabled: bool = True
    gyro_range: float = math.radians(250.0)
    gyro_bits: int = 16
    gyro_noise_density: float = math.radians(0.005)
    gyro_bias_tolerance: float = math.radians(20.0)
    gyro_bias_walk: float = math.radians(0.002)
    tolerance_sigmas: float = 3.0
    quantise: bool = True

    def __post_init__(self) -> None:
        _require(self.rate_hz, "rate_hz", positive=True)
        if self.bandwidth_hz is not None:
            _require(self.bandwidth_hz, "bandwidth_hz", positive=True)
        for name in ("accel_range", "gyro_range", "tolerance_sigmas"):
            _require(getattr(self, name), name, positive=True)
        for name in NOISE_TERMS:
            _require(getattr(self, name), name, positive=False)
        for name in ("accel_bits", "gyro_bits"):
            bits = getattr(self, name)
            if isinstance(bits, bool) or not isinstance(bits, int) or not 2 <= bits <= 32:
                raise ValueError(f"{name} must be an integer in 2..32, got {bits!r}")
        for name in ("gyro_enabled", "quantise"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")

    @classmethod
    def datasheet(cls, **changes: object) -> ImuConfig:
        """The MPU-6050 as its datasheet describes it (the defaults), with optional changes."""
        return cls(**changes)

    @classmethod
    def noiseless(cls, quantise: bool = True, **changes: object) -> ImuConfig:
        """No white noise and no bias; still saturated, and quantised unless ``quantise=False``.

        The paper's simulations feed the codec ideal accelerations; this is the
        closest a 16-bit sensor gets to them.
        """
        zero = {
            "accel_noise_density": 0.0,
            "accel_bias_tolerance": 0.0,
            "accel_bias_walk": 0.0,
            "gyro_noise_density": 0.0,
            "gyro_bias_tolerance": 0.0,
            "gyro_bias_walk": 0.0,
        }
        return cls(**{**zero, "quantise": quantise, **changes})

    @property
    def period(self) -> float:
        """Seconds between samples."""
        return 1.0 / self.rate_hz

    @property
    def noise_bandwidth(self) -> float:
        """The bandwidth the white noise is integrated over, Hz."""
        return self.rate_hz / 2.0 if self.bandwidth_hz is None else self.bandwidth_hz

    @property
    def accel_lsb(self) -> float:
        """One accelerometer count, m/s² (4 g / 65536 by default)."""
        return 2.0 * self.accel_range / 2**self.accel_bits

    @property
    def gyro_lsb(self) -> float:
        """One gyro count, rad/s (500 °/s / 65536 by default)."""
        return 2.0 * self.gyro_range / 2**self.gyro_bits

    @property
    def accel_noise_sigma(self) -> float:
        """White noise per accel axis and sample, m/s²."""
        return self.accel_noise_density * math.sqrt(self.noise_bandwidth)

    @property
    def gyro_noise_sigma(self) -> float:
        """White noise per gyro sample, rad/s."""
        return self.gyro_noise_density * math.sqrt(self.noise_bandwidth)

    @property
    def accel_bias_sigma(self) -> float:
        """σ of the constant per-axis accel bias drawn at start, m/s²."""
        return self.accel_bias_tolerance / self.tolerance_sigmas

    @property
    def gyro_bias_sigma(self) -> float:
        """σ of the zero-rate offset drawn at start, rad/s."""
        return self.gyro_bias_tolerance / self.tolerance_sigmas


@dataclass(frozen=True)
class ImuSamples:
    """The samples of the robots whose sample time came in one :meth:`ImuArray.update`.

    Attributes:
        robot: ``(k,)`` robot indices, ascending.
        t: ``(k,)`` sample times, s.
        accel: ``(k, 2)`` measured body-frame acceleration, m/s².
        gyro: ``(k,)`` measured z rate, rad/s; NaN where the gyro is disabled.
        true_accel: ``(k, 2)`` the mean body-frame acceleration the sensor saw.
        true_gyro: ``(k,)`` the mean z rate over the sample period.
    """

    robot: NDArray[np.int64]
    t: NDArray[np.float64]
    accel: NDArray[np.float64]
    gyro: NDArray[np.float64]
    true_accel: NDArray[np.float64]
    true_gyro: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.robot)


def digitise(x: ArrayLike, full_scale: ArrayLike, bits: ArrayLike) -> NDArray[np.float64]:
    """Saturate and round to a signed ``bits``-bit ADC over ``±full_scale``, in input units.

    Codes run from ``-2**(bits-1)`` to ``2**(bits-1) - 1``, as a two's-complement
    register does, so positive saturation is one LSB below full scale. The IMUs'
    own relation (:func:`swarm.sim.kernels.digitise`), element by element.

    >>> lsb = 4 * G / 65536
    >>> (digitise([0.4 * lsb, 0.6 * lsb, -1.0, 3 * G, -3 * G], 2 * G, 16) / lsb).round(6).tolist()
    [0.0, 1.0, -1671.0, 32767.0, -32768.0]
    """
    from swarm.sim.kernels import digitise as relation  # numba only where sensors are simulated

    return np.vectorize(relation, otypes=[np.float64])(
        x, full_scale, np.asarray(bits, dtype=np.float64), True
    )


class ImuArray:
    """The IMUs of ``n`` robots, each with its own configuration and rate, updated together.

    Call :meth:`update` every physics step; each robot samples when its next
    sample time ``t0 + k·T`` has come. A step in which some robot samples is one
    call of :func:`swarm.sim.kernels.imu_sample`, a loop over the robots due; the
    other steps are a comparison with the soonest sample time.

    The first call records each robot's velocity and heading (it should be at
    ``t0``, with the robots as they start); the first sample follows at
    ``t0 + T``. Run the physics at least as fast as the fastest IMU: a robot
    samples at most once per call.

    Random draws, all from ``rng`` and always in the same order: at construction
    an ``(n, 3)`` standard normal block (accel bias x, y; gyro bias), then per
    update a ``(k, 6)`` block for the ``k`` robots sampling, in robot order
    (accel noise x, y; gyro noise; accel walk x, y; gyro walk). The same seed and
    the same calls give the same samples.

    Args:
        configs: one configuration for all robots, or one per robot.
        n: number of robots.
        rng: the run's generator; the only source of randomness.
        t0: the time the IMUs start.
    """

    def __init__(
        self, configs: ImuConfig | Sequence[ImuConfig], n: int, rng: np.random.Generator, t0: float = 0.0
    ) -> None:
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        configs = [configs] * n if isinstance(configs, ImuConfig) else list(configs)
        if len(configs) != n:
            raise ValueError(f"need one ImuConfig per robot: {n} robots, {len(configs)} configs")
        if not all(isinstance(c, ImuConfig) for c in configs):
            raise TypeError("configs must be ImuConfig instances")
        from swarm.sim import kernels as k  # numba only where sensors are simulated (kinematics)

        self._sample = k.imu_sample
        self.configs = tuple(configs)
        self.n = n
        self.t0 = float(t0)
        self._rng = rng

        def column(attr: str) -> NDArray:
            return np.array([getattr(c, attr) for c in configs])

        # Each robot's configuration and state, a row each, in the kernel's columns (kernels.PERIOD …
        # GYRO_BITS and kernels.T_REF … DUE_TIME); the views below name their columns.
        self._config = np.empty((n, 11))
        for col, attr in (
            (k.PERIOD, "period"),
            (k.ACCEL_SIGMA, "accel_noise_sigma"),
            (k.GYRO_SIGMA, "gyro_noise_sigma"),
            (k.ACCEL_WALK, "accel_bias_walk"),
            (k.GYRO_WALK, "gyro_bias_walk"),
            (k.GYRO_ON, "gyro_enabled"),
            (k.QUANTISE, "quantise"),
            (k.ACCEL_RANGE, "accel_range"),
            (k.ACCEL_BITS, "accel_bits"),
            (k.GYRO_RANGE, "gyro_range"),
            (k.GYRO_BITS, "gyro_bits"),
        ):
            self._config[:, col] = column(attr)
        self._period = self._config[:, k.PERIOD]
        self._state = state = np.zeros((n, 10))
        self._t_ref = state[:, k.T_REF]  # per robot: time of the last sample
        self._v_ref = state[:, k.VX_REF : k.VY_REF + 1]
        self._h_ref, self._w_ref = state[:, k.H_REF], state[:, k.W_REF]
        self._accel_bias = state[:, k.ACCEL_BIAS_X : k.ACCEL_BIAS_Y + 1]
        self._gyro_bias = state[:, k.GYRO_BIAS]
        self._next_time, self._due_time = state[:, k.NEXT_TIME], state[:, k.DUE_TIME]
        z = rng.standard_normal((n, 3))
        self._accel_bias[:] = z[:, :2] * column("accel_bias_sigma")[:, None]
        self._gyro_bias[:] = z[:, 2] * column("gyro_bias_sigma")
        self._next = np.ones(n, dtype=np.int64)  # index k of each robot's next sample time t0 + kT
        self._next_time[:] = self.t0 + self._next * self._period  # kept with _next
        self._due_time[:] = self._next_time - _EPS  # from when each counts as due
        self._soonest = math.inf
        self._started = False
        self._t_last = -math.inf

    @property
    def accel_bias(self) -> NDArray[np.float64]:
        """``(n, 2)`` current accel biases (ground truth, for tests and estimators' scoring)."""
        return self._accel_bias.copy()

    @property
    def gyro_bias(self) -> NDArray[np.float64]:
        """``(n,)`` current gyro zero-rate offsets."""
        return self._gyro_bias.copy()

    @property
    def next_sample_time(self) -> NDArray[np.float64]:
        """``(n,)`` when each robot samples next; a copy."""
        return self._next_time.copy()

    def update(
        self, t: float, velocity_world: ArrayLike, heading: ArrayLike, omega: ArrayLike
    ) -> ImuSamples | None:
        """Advance to time ``t``; return the samples of the robots whose time has come, or ``None``.

        The accelerometer reads the mean acceleration over the sample period,
        ``(v(t) − v(t_prev)) / (t − t_prev)`` in the world frame, rotated into the
        body frame by ``−heading(t)``; the gyro reads the mean rate
        ``Δheading / (t − t_prev)``. ``omega`` resolves whole turns: the heading
        change is taken on the branch nearest the trapezoidal integral of
        ``omega``, so a heading wrapped to ``(−π, π]`` reads as well as an
        unwrapped one.

        Args:
            t: simulation time, s; never decreasing.
            velocity_world: ``(n, 2)`` linear velocities in the world frame, m/s.
            heading: ``(n,)`` headings, rad.
            omega: ``(n,)`` angular rates, rad/s.
        """
        t = float(t)
        if self._started and self._soonest - _EPS > t >= self._t_last:
            self._t_last = t
            return None  # nobody is due: most ticks, at 100 Hz physics and 10 Hz sampling
        v = _array(velocity_world, (self.n, 2), "velocity_world")
        h = _array(heading, (self.n,), "heading")
        w = _array(omega, (self.n,), "omega")
        if not t >= self._t_last:
            raise ValueError(f"time went backwards: {t} after {self._t_last}")
        self._t_last = t
        if not self._started:
            if not (np.isfinite(v).all() and np.isfinite(h).all() and np.isfinite(w).all()):
                raise ValueError("velocity_world, heading and omega must be finite")
            self._started = True
            self._t_ref[:] = t
            self._v_ref[:], self._h_ref[:], self._w_ref[:] = v, h, w
            after = np.floor((t - self.t0 + _EPS) / self._period).astype(np.int64) + 1
            self._next[:] = np.maximum(after, 1)
            self._next_time[:] = self.t0 + self._next * self._period
            self._due_time[:] = self._next_time - _EPS
            self._soonest = float(np.min(self._next_time))
            return None
        due = np.flatnonzero(t >= self._due_time)
        if due.size == 0:
            return None
        z = self._rng.standard_normal((due.size, 6))
        accel, true_accel = np.empty((due.size, 2)), np.empty((due.size, 2))
        gyro, true_gyro = np.empty(due.size), np.empty(due.size)
        self._soonest = self._sample(
            t,
            self.t0,
            _EPS,
            due,
            v,
            h,
            w,
            z,
            self._config,
            self._state,
            self._next,
            accel,
            gyro,
            true_accel,
            true_gyro,
        )
        return ImuSamples(due, np.full(due.size, t), accel, gyro, true_accel, true_gyro)


def _require(value: object, name: str, positive: bool) -> None:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or (value <= 0 if positive else value < 0):
        kind = "positive" if positive else "non-negative"
        raise ValueError(f"{name} must be a finite {kind} number, got {value!r}")


def _array(x: ArrayLike, shape: tuple[int, ...], name: str) -> NDArray[np.float64]:
    """``x`` as a float array of ``shape`` (whether it is finite, the kernel checks)."""
    a = np.asarray(x, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    return a
