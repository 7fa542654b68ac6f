"""The MPU-6050-like IMU: mean acceleration in the body frame, range, resolution, noise, seeds, rates."""

import math

import numpy as np
import pytest

from agents.eightstar import STANDARD_GRAVITY as G
from swarm.sim.imu import ImuArray, ImuConfig, digitise

DT = 0.01  # a 100 Hz physics step


def drive(imu, seconds, velocity, heading, omega=None):
    """Call ``imu.update`` every physics step from t0; ``velocity(t)`` etc. give (n, ...) arrays."""
    out = []
    for step in range(round(seconds / DT) + 1):
        t = imu.t0 + step * DT
        w = np.zeros(imu.n) if omega is None else omega(t)
        sample = imu.update(t, velocity(t), heading(t), w)
        if sample is not None:
            out.append(sample)
    return out


def stack(samples, field):
    return np.concatenate([getattr(s, field) for s in samples])


def test_defaults_are_the_datasheet_figures():
    c = ImuConfig.datasheet()
    assert c == ImuConfig()
    assert c.rate_hz == 10.0 and c.noise_bandwidth == 5.0
    assert c.accel_lsb == pytest.approx(G / 16384)  # 16384 LSB/g at ±2 g
    assert c.gyro_lsb == pytest.approx(math.radians(1 / 131), rel=1e-3)  # 131 LSB/(°/s) at ±250 °/s
    assert c.accel_noise_sigma == pytest.approx(400e-6 * G * math.sqrt(5.0))
    assert c.gyro_noise_sigma == pytest.approx(math.radians(0.005) * math.sqrt(5.0))
    assert c.accel_bias_sigma == pytest.approx(0.050 * G / 3)
    assert c.gyro_bias_sigma == pytest.approx(math.radians(20.0) / 3)


@pytest.mark.parametrize(
    "change",
    [
        {"rate_hz": 0.0},
        {"bandwidth_hz": -1.0},
        {"accel_range": float("nan")},
        {"accel_bits": 1},
        {"gyro_bits": 16.0},
        {"accel_noise_density": -1e-3},
        {"tolerance_sigmas": 0},
        {"quantise": 1},
    ],
)
def test_bad_fields_are_rejected_by_name(change):
    (name,) = change
    with pytest.raises(ValueError, match=name):
        ImuConfig(**change)


def test_constant_acceleration_of_a_rotated_robot_reads_in_its_body_frame():
    # Two robots under a = (1.0, 0.5) m/s²: one with heading 0, one turned by +90°.
    # In the body of the turned robot the world x axis points to its right (−y_body),
    # the world y axis forward: a_body = (0.5, −1.0).
    a = np.array([1.0, 0.5])
    imu = ImuArray(ImuConfig.noiseless(quantise=False), 2, np.random.default_rng(0))
    samples = drive(
        imu, 2.0, lambda t: np.tile(a * t + [0.2, 0.0], (2, 1)), lambda t: np.array([0, np.pi / 2])
    )
    assert len(samples) == 20 and samples[0].t[0] == pytest.approx(0.1)
    accel = np.stack([s.accel for s in samples])
    assert np.allclose(accel[:, 0], [1.0, 0.5], atol=1e-9)
    assert np.allclose(accel[:, 1], [0.5, -1.0], atol=1e-9)
    assert np.allclose(stack(samples, "gyro"), 0.0)
    assert np.array_equal(stack(samples, "accel"), stack(samples, "true_accel"))


def test_quantised_noiseless_reading_is_the_nearest_count():
    lsb = 4 * G / 65536
    imu = ImuArray(ImuConfig.noiseless(), 1, np.random.default_rng(0))
    a = np.array([[0.123456, -0.654321]])
    (first, *_) = drive(imu, 0.2, lambda t: a * t, lambda t: np.zeros(1))
    assert np.allclose(first.accel, np.rint(a / lsb) * lsb, atol=1e-12)


def test_saturation_at_two_g():
    imu = ImuArray(ImuConfig.noiseless(), 1, np.random.default_rng(0))
    samples = drive(imu, 0.5, lambda t: np.array([[30.0 * t, -30.0 * t]]), lambda t: np.zeros(1))
    accel = stack(samples, "accel")
    assert np.allclose(accel[:, 0], 2 * G - 4 * G / 65536)  # the largest code, 32767
    assert np.allclose(accel[:, 1], -2 * G)  # the smallest, −32768
    assert np.allclose(stack(samples, "true_accel"), [30.0, -30.0])
    unquantised = ImuArray(ImuConfig.noiseless(quantise=False), 1, np.random.default_rng(0))
    (first, *_) = drive(unquantised, 0.1, lambda t: np.array([[30.0 * t, 0.0]]), lambda t: np.zeros(1))
    assert first.accel[0, 0] == 2 * G


def test_quantisation_step_is_four_g_over_65536():
    lsb = 4 * G / 65536
    ramp = np.linspace(-0.01, 0.01, 2001)
    levels = np.unique(digitise(ramp, 2 * G, 16))
    assert np.allclose(np.diff(levels), lsb)
    assert np.allclose(levels / lsb, np.rint(levels / lsb), atol=1e-9)
    gyro_levels = np.unique(digitise(np.linspace(-0.01, 0.01, 2001), math.radians(250), 16))
    assert np.allclose(np.diff(gyro_levels), math.radians(500) / 65536)


def test_noise_matches_its_sigma_and_the_bias_stays_constant():
    config = ImuConfig(accel_bias_walk=0.0, gyro_bias_walk=0.0)
    n = 1000
    imu = ImuArray(config, n, np.random.default_rng(7))
    bias_a, bias_g = imu.accel_bias, imu.gyro_bias
    samples = drive(imu, 10.0, lambda t: np.zeros((n, 2)), lambda t: np.zeros(n))  # 100 per robot
    accel = np.stack([s.accel for s in samples])  # (samples, n, 2)
    gyro = np.stack([s.gyro for s in samples])
    assert accel.shape == (100, n, 2)
    # every sample is truth + the same bias + white noise: the per-robot mean is the bias
    assert np.allclose(accel.mean(axis=0), bias_a, atol=5 * config.accel_noise_sigma / 10)
    assert np.array_equal(imu.accel_bias, bias_a) and np.array_equal(imu.gyro_bias, bias_g)
    quantum = (config.accel_lsb**2 / 12, config.gyro_lsb**2 / 12)
    assert np.std(accel - bias_a) == pytest.approx(
        math.sqrt(config.accel_noise_sigma**2 + quantum[0]), rel=0.03
    )
    assert np.std(gyro - bias_g) == pytest.approx(
        math.sqrt(config.gyro_noise_sigma**2 + quantum[1]), rel=0.03
    )
    # the biases across robots follow the 3σ reading of the datasheet tolerances
    assert np.std(bias_a) == pytest.approx(config.accel_bias_sigma, rel=0.06)
    assert np.std(bias_g) == pytest.approx(config.gyro_bias_sigma, rel=0.1)
    # an early half and a late half see the same bias
    early, late = accel[:50].mean(axis=0), accel[50:].mean(axis=0)
    assert np.abs(early - late).max() < 6 * config.accel_noise_sigma / 5


def test_bias_walks_at_the_configured_rate():
    config = ImuConfig(accel_noise_density=0.0, gyro_noise_density=0.0, quantise=False)
    n = 2000
    imu = ImuArray(config, n, np.random.default_rng(3))
    start = imu.accel_bias
    drive(imu, 25.0, lambda t: np.zeros((n, 2)), lambda t: np.zeros(n))
    drift = imu.accel_bias - start
    assert np.std(drift) == pytest.approx(config.accel_bias_walk * 5.0, rel=0.05)  # σ·√(25 s)


def motion(n):
    rates = np.linspace(0.1, 0.5, n)

    def velocity(t):
        return np.stack([np.cos(rates * t), np.sin(2 * rates * t)], axis=1)

    return velocity, (lambda t: rates * t), (lambda t: rates + 0 * t)


def run(seed, configs, n=4, seconds=3.0):
    imu = ImuArray(configs, n, np.random.default_rng(seed))
    return drive(imu, seconds, *motion(n))


def test_same_seed_gives_identical_samples_and_another_seed_does_not():
    a, b, c = run(11, ImuConfig()), run(11, ImuConfig()), run(12, ImuConfig())
    for field in ("robot", "t", "accel", "gyro", "true_accel", "true_gyro"):
        assert np.array_equal(stack(a, field), stack(b, field))
    assert np.array_equal(stack(a, "true_accel"), stack(c, "true_accel"))
    assert not np.array_equal(stack(a, "accel"), stack(c, "accel"))
    assert not np.array_equal(stack(a, "gyro"), stack(c, "gyro"))


def test_mixed_rates_give_each_robot_its_own_number_of_samples():
    slow, fast = ImuConfig(), ImuConfig(rate_hz=50.0)
    configs = [slow, fast, slow, fast, fast]
    samples = run(0, configs, n=5, seconds=10.0)
    robots = stack(samples, "robot")
    assert np.bincount(robots).tolist() == [100, 500, 100, 500, 500]
    times = stack(samples, "t")
    assert np.allclose(times[robots == 0], 0.1 * np.arange(1, 101))
    assert np.allclose(times[robots == 1], 0.02 * np.arange(1, 501))
    # at 0.02 s only the 50 Hz robots sample
    assert run(0, configs, n=5)[0].robot.tolist() == [1, 3, 4]


def test_a_robot_reads_the_same_whether_it_samples_alone_or_with_the_others():
    """Every robot due at once (read through views) and a few due (gathered) are the same sums."""
    slow, fast = ImuConfig.noiseless(), ImuConfig.noiseless(rate_hz=50.0)

    def velocity(t):
        return np.array([[np.sin(k + 3.0 * t), np.cos(k - 2.0 * t)] for k in range(3)])

    def heading(t):
        return np.array([0.7 * t, -0.4 * t + 1.0, 1.3 * t])

    together = drive(ImuArray(slow, 3, np.random.default_rng(0)), 2.0, velocity, heading)
    mixed = drive(ImuArray([slow, fast, slow], 3, np.random.default_rng(0)), 2.0, velocity, heading)
    assert all(s.robot.tolist() == [0, 1, 2] for s in together)
    assert any(s.robot.tolist() == [1] for s in mixed)  # some ticks only the fast robot samples
    for robot in (0, 2):
        alone = [(s.t[s.robot == robot], s.accel[s.robot == robot]) for s in mixed if robot in s.robot]
        assert len(alone) == len(together)
        for (t, accel), s in zip(alone, together, strict=True):
            assert np.array_equal(t, s.t[[robot]]) and np.array_equal(accel, s.accel[[robot]])


def test_gyro_reads_the_mean_rate_even_from_a_wrapped_heading():
    config = ImuConfig.noiseless(quantise=False)
    omega = 3.0
    imu = ImuArray(config, 2, np.random.default_rng(0))
    heading = lambda t: np.array([omega * t, math.remainder(omega * t, 2 * math.pi)])  # noqa: E731
    samples = drive(imu, 5.0, lambda t: np.zeros((2, 2)), heading, lambda t: np.full(2, omega))
    assert np.allclose(stack(samples, "gyro"), omega)
    assert np.allclose(stack(samples, "true_gyro"), omega)


def test_disabled_gyro_reads_nan():
    imu = ImuArray([ImuConfig(gyro_enabled=False), ImuConfig()], 2, np.random.default_rng(0))
    samples = drive(imu, 1.0, lambda t: np.zeros((2, 2)), lambda t: np.zeros(2))
    gyro = np.stack([s.gyro for s in samples])
    assert np.isnan(gyro[:, 0]).all() and np.isfinite(gyro[:, 1]).all()
    assert np.isfinite(np.stack([s.true_gyro for s in samples])).all()


def test_first_sample_comes_one_period_after_t0():
    imu = ImuArray(ImuConfig(), 1, np.random.default_rng(0), t0=5.0)
    assert imu.update(5.0, np.zeros((1, 2)), np.zeros(1), np.zeros(1)) is None
    assert imu.update(5.05, np.zeros((1, 2)), np.zeros(1), np.zeros(1)) is None
    sample = imu.update(5.1, np.zeros((1, 2)), np.zeros(1), np.zeros(1))
    assert sample is not None and sample.t.tolist() == [5.1] and len(sample) == 1


def test_bad_calls_are_rejected():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="one ImuConfig per robot"):
        ImuArray([ImuConfig()], 2, rng)
    with pytest.raises(TypeError, match="Generator"):
        ImuArray(ImuConfig(), 2, 42)
    imu = ImuArray(ImuConfig(), 2, rng)
    with pytest.raises(ValueError, match="velocity_world"):
        imu.update(0.0, np.zeros((3, 2)), np.zeros(2), np.zeros(2))
    imu.update(1.0, np.zeros((2, 2)), np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="backwards"):
        imu.update(0.5, np.zeros((2, 2)), np.zeros(2), np.zeros(2))


def reference_run(configs, seed, steps, velocity, heading, omega):
    """The IMUs in numpy, whole arrays at a time: the oracle the compiled kernel is checked by.

    Draws from the generator as ImuArray does; returns every sample as (robots, t, accel, gyro).
    """
    rng = np.random.default_rng(seed)
    col = {k: np.array([getattr(c, k) for c in configs], dtype=float) for k in vars(ImuConfig())}
    for k in ("period", "accel_noise_sigma", "gyro_noise_sigma", "accel_bias_sigma", "gyro_bias_sigma"):
        col[k] = np.array([getattr(c, k) for c in configs])
    z = rng.standard_normal((len(configs), 3))
    bias_a, bias_g = z[:, :2] * col["accel_bias_sigma"][:, None], z[:, 2] * col["gyro_bias_sigma"]
    v_ref, h_ref, w_ref = velocity(0.0), heading(0.0), omega(0.0)
    t_ref = np.zeros(len(configs))
    due_time = col["period"] - 1e-9
    out = []

    def read(x, full, bits, quantise):
        half = 2.0 ** (bits - 1.0)
        lsb = full / half
        coded = np.minimum(np.maximum(np.rint(x / lsb), -half), half - 1.0) * lsb
        return np.where(quantise, coded, np.minimum(np.maximum(x, -full), full))

    for step in range(1, steps):
        t = step * DT
        v, h, w = velocity(t), heading(t), omega(t)
        due = np.flatnonzero(t >= due_time)
        if due.size == 0:
            continue
        dt = t - t_ref[due]
        a = (v[due] - v_ref[due]) / dt[:, None]
        c, s = np.cos(h[due]), np.sin(h[due])
        true_accel = np.stack([c * a[:, 0] + s * a[:, 1], c * a[:, 1] - s * a[:, 0]], axis=1)
        dh = h[due] - h_ref[due]
        dh -= 2 * np.pi * np.rint((dh - 0.5 * (w[due] + w_ref[due]) * dt) / (2 * np.pi))
        z = rng.standard_normal((due.size, 6))
        bias_a[due] += z[:, 3:5] * (col["accel_bias_walk"][due] * np.sqrt(dt))[:, None]
        bias_g[due] += z[:, 5] * col["gyro_bias_walk"][due] * np.sqrt(dt)
        accel = true_accel + bias_a[due] + z[:, 0:2] * col["accel_noise_sigma"][due, None]
        gyro = dh / dt + bias_g[due] + z[:, 2] * col["gyro_noise_sigma"][due]
        q = col["quantise"][due] > 0
        accel = read(accel, col["accel_range"][due, None], col["accel_bits"][due, None], q[:, None])
        gyro = read(gyro, col["gyro_range"][due], col["gyro_bits"][due], q)
        gyro = np.where(col["gyro_enabled"][due] > 0, gyro, np.nan)
        out.append((due, t, accel, gyro))
        t_ref[due], v_ref[due], h_ref[due], w_ref[due] = t, v[due], h[due], w[due]
        due_time[due] = (np.floor((t + 1e-9) / col["period"][due]) + 1) * col["period"][due] - 1e-9
    return out


def test_the_compiled_imu_equals_the_numpy_reference_bit_for_bit():
    kinds = [ImuConfig(), ImuConfig(rate_hz=50.0), ImuConfig(quantise=False), ImuConfig(gyro_enabled=False)]
    configs = [kinds[i % 4] for i in range(9)]
    velocity, heading, omega = motion(9)
    imu = ImuArray(configs, 9, np.random.default_rng(4))
    samples = drive(imu, 3.0, velocity, heading, omega)
    reference = reference_run(configs, 4, round(3.0 / DT) + 1, velocity, heading, omega)
    assert len(samples) == len(reference)
    for s, (robots, t, accel, gyro) in zip(samples, reference, strict=True):
        assert s.robot.tolist() == robots.tolist() and s.t.tolist() == [t] * len(robots)
        assert np.array_equal(s.accel, accel) and np.array_equal(s.gyro, gyro, equal_nan=True)
