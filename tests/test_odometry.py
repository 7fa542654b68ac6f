"""Wheel odometry: perfect is the truth bit for bit, each error behaves as its model says, UMBmark."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.sim.kinematics import AckermannLimits, DiffDriveLimits, Fleet, unicycle_step
from swarm.sim.odometry import PRESETS, OdometryConfig, WheelOdometry, umbmark

TB3_TRACK = 0.160  # TurtleBot3 Burger wheel separation, m (ROBOTIS firmware)


def diff_robots(config, n, track=TB3_TRACK, seed=0, start=None):
    return WheelOdometry(
        config,
        np.random.default_rng(seed),
        is_ackermann=np.zeros(n, dtype=bool),
        track_width=np.full(n, track),
        wheelbase=np.full(n, np.nan),
        start_poses=start,
    )


def cars(config, n, wheelbase=0.3, seed=0):
    return WheelOdometry(
        config,
        np.random.default_rng(seed),
        is_ackermann=np.ones(n, dtype=bool),
        track_width=np.full(n, np.nan),
        wheelbase=np.full(n, wheelbase),
    )


def test_presets_and_their_numbers():
    assert PRESETS == ("perfect", "typical")
    assert OdometryConfig.preset("typical") == OdometryConfig() == OdometryConfig.typical()
    assert OdometryConfig.preset("perfect") == OdometryConfig.perfect()
    typical = OdometryConfig.typical()
    assert typical.ticks_per_rev == 4096 and typical.wheel_radius == 0.033  # TurtleBot3 XL430, 33 mm wheel
    assert typical.tick == pytest.approx(2 * math.pi * 0.033 / 4096)  # 0.0506 mm of travel a tick
    assert typical.steer_lsb == pytest.approx(math.radians(360 / 4096))
    assert (typical.diameter_ratio, typical.track_ratio) == (1.001, 1.01)
    perfect = OdometryConfig.perfect()
    assert perfect.tick == 0.0 and perfect.steer_lsb == 0.0 and perfect.slip_variance == 0.0
    with pytest.raises(ValueError, match="preset"):
        OdometryConfig.preset("calibrated")


@pytest.mark.parametrize(
    "change",
    [
        {"ticks_per_rev": 0},
        {"ticks_per_rev": 4096.0},
        {"wheel_radius": -0.03},
        {"diameter_ratio": 0.0},
        {"track_ratio": float("nan")},
        {"slip_variance": -1e-6},
        {"steer_noise": -0.1},
        {"steer_bias": float("inf")},
    ],
)
def test_bad_fields_are_rejected_by_name(change):
    (name,) = change
    with pytest.raises(ValueError, match=name):
        OdometryConfig(**change)


def test_bad_construction_and_inputs():
    rng = np.random.default_rng(0)
    with pytest.raises(TypeError, match="Generator"):
        WheelOdometry(OdometryConfig(), 0, is_ackermann=[False], track_width=[0.2], wheelbase=[np.nan])
    with pytest.raises(ValueError, match="track_width"):
        WheelOdometry(OdometryConfig(), rng, is_ackermann=[False], track_width=[np.nan], wheelbase=[0.3])
    with pytest.raises(ValueError, match="one OdometryConfig per robot"):
        WheelOdometry([OdometryConfig()] * 2, rng, is_ackermann=[True], track_width=[0.2], wheelbase=[0.3])
    odo = diff_robots(OdometryConfig(), 2)
    with pytest.raises(ValueError, match="shape"):
        odo.step([0.1], [0.0, 0.0], 0.1)
    with pytest.raises(ValueError, match="dt"):
        odo.step([0.1, 0.1], [0.0, 0.0], 0.0)
    with pytest.raises(ValueError, match="finite"):
        odo.step([np.nan, 0.1], [0.0, 0.0], 0.1)


@settings(max_examples=40, deadline=None)
@given(
    kinds=st.lists(st.booleans(), min_size=1, max_size=6),
    steps=st.lists(
        st.lists(st.tuples(st.floats(-1.0, 1.0), st.floats(-2.0, 2.0)), min_size=6, max_size=6),
        min_size=1,
        max_size=30,
    ),
    dt=st.floats(0.001, 0.2),
    start=st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-4, 4)),
)
def test_perfect_is_the_integrated_truth_bit_for_bit(kinds, steps, dt, start):
    n = len(kinds)
    car = np.array(kinds)
    odo = WheelOdometry(
        OdometryConfig.perfect(),
        np.random.default_rng(1),
        is_ackermann=car,
        track_width=np.where(car, np.nan, 0.3),
        wheelbase=np.where(car, 0.25, np.nan),
        start_poses=np.tile(start, (n, 1)),
    )
    truth = np.tile(np.array(start, dtype=float), (n, 1))
    for row in steps:
        v, omega = np.array(row[:n]).T
        reading = odo.step(v, omega, dt)
        truth = unicycle_step(truth, v, omega, dt)
        assert np.array_equal(reading.pose, truth)
        assert np.array_equal(reading.speed, v) and np.array_equal(reading.yaw_rate, omega)
        assert np.array_equal(reading.d_forward, v * dt) and np.array_equal(reading.d_theta, omega * dt)


def test_perfect_follows_a_mixed_fleet_with_its_steering_exactly():
    fleet = Fleet(
        [DiffDriveLimits(), AckermannLimits(), DiffDriveLimits(track_width=0.16), AckermannLimits()]
    )
    start = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.5], [-3.0, 1.0, 3.0], [5.0, 5.0, -1.0]])
    odo = WheelOdometry.for_fleet(fleet, OdometryConfig.perfect(), np.random.default_rng(2), start)
    truth = start.copy()
    rng = np.random.default_rng(3)
    for _ in range(300):
        v, omega = fleet.step(rng.uniform(-0.5, 1.0, 4), rng.uniform(-2, 2, 4), dt=0.01)
        reading = odo.step(v, omega, 0.01, steer=fleet.steer)
        truth = unicycle_step(truth, v, omega, 0.01)
    assert np.array_equal(reading.pose, truth)
    assert np.array_equal(reading.steer[fleet.is_ackermann], fleet.steer[fleet.is_ackermann])
    assert np.all(np.isnan(reading.steer[~fleet.is_ackermann]))


def drive_square(odo, n_cw, laps=1, dt=0.2, speed=0.2, rate=0.5, side=4.0):
    """UMBmark's square (4 m sides, turns on the spot), clockwise for the first ``n_cw`` robots.

    The robots drive the true square; the odometry's end position is its return error.
    (UMBmark drives the square by odometry and measures the true return position: to
    first order in the small errors, the same size.) Returns the poses after each lap.
    """
    n = odo.n
    turn_sign = np.where(np.arange(n) < n_cw, -1.0, 1.0)
    leg_steps = round(side / speed / dt)
    turn_steps = math.ceil(math.pi / 2 / rate / dt)
    turn_rate = math.pi / 2 / (turn_steps * dt)
    ends = []
    for _ in range(laps):
        for _ in range(4):
            for _ in range(leg_steps):
                reading = odo.step(np.full(n, side / (leg_steps * dt)), np.zeros(n), dt)
            for _ in range(turn_steps):
                reading = odo.step(np.zeros(n), turn_sign * turn_rate, dt)
        ends.append(reading.pose)
    return ends


def test_umbmark_square_typical_drifts_by_the_published_order_perfect_not_at_all():
    # Five runs each way, as UMBmark prescribes, all at once: robots 0–4 clockwise, 5–9 counter.
    (perfect,) = drive_square(diff_robots(OdometryConfig.perfect(), 10), 5)
    assert np.allclose(perfect, [[0.0, 0.0, -2 * math.pi]] * 5 + [[0.0, 0.0, 2 * math.pi]] * 5, atol=1e-9)
    (end,) = drive_square(diff_robots(OdometryConfig.typical(), 10), 5)
    e_max = umbmark(end[:5, :2], end[5:, :2])
    # Uncalibrated robots in Borenstein & Feng (1996) come back a few hundred millimetres off.
    assert 0.2 < e_max < 0.8


def test_systematic_drift_grows_with_distance_and_differs_by_direction():
    config = OdometryConfig.typical(slip_variance=0.0, ticks_per_rev=None)
    one, two = drive_square(diff_robots(config, 2), 1, laps=2)
    assert not np.allclose(one[0, :2], one[1, :2], atol=0.05)  # UMBmark's point: CW and CCW differ
    assert umbmark(one[:1, :2], one[1:, :2]) == pytest.approx(0.45, abs=0.1)  # the 0.2 < e_max < 0.8 above
    for k in range(2):
        assert np.hypot(*two[k, :2]) > 1.5 * np.hypot(*one[k, :2])


def test_slip_variance_grows_with_distance_as_k_times_distance():
    k, n, dt, speed = 1e-4, 4000, 0.1, 0.5
    config = OdometryConfig.perfect(slip_variance=k)
    for metres in (1.0, 4.0):
        odo = diff_robots(config, n, seed=7)
        travelled = np.zeros(n)
        for _ in range(round(metres / speed / dt)):
            reading = odo.step(np.full(n, speed), np.zeros(n), dt)
            travelled += reading.d_forward
        # Forward: the mean of two wheels, each of variance k·d. Heading: their difference over b.
        assert np.var(travelled) == pytest.approx(k * metres / 2, rel=0.1)
        assert np.var(reading.pose[:, 2]) == pytest.approx(2 * k * metres / TB3_TRACK**2, rel=0.1)
        assert abs(np.mean(reading.pose[:, 2])) < 4 * math.sqrt(2 * k * metres / n) / TB3_TRACK


def test_wheel_diameters_and_track_width_err_as_umbmark_defines_them():
    e_d, e_b = 1.01, 1.05
    # Straight: a bigger right wheel turns less, so the odometry believes it turned right.
    odo = diff_robots(OdometryConfig.perfect(diameter_ratio=e_d), 1)
    reading = odo.step([1.0], [0.0], 1.0)
    c_left, c_right = (e_d + 1) / 2, (e_d + 1) / (2 * e_d)
    assert reading.d_theta[0] == pytest.approx((c_right - c_left) / TB3_TRACK) and reading.d_theta[0] < 0
    assert reading.d_forward[0] == pytest.approx((c_left + c_right) / 2)
    # On the spot: a track really wider than assumed reads every turn E_b times too large.
    odo = diff_robots(OdometryConfig.perfect(track_ratio=e_b), 1)
    assert odo.step([0.0], [1.0], 0.5).d_theta[0] == pytest.approx(0.5 * e_b)
    # Scale: wheels 2 % bigger than nominal read 2 % short.
    odo = diff_robots(OdometryConfig.perfect(scale=1.02), 1)
    assert odo.step([1.0], [0.0], 1.0).d_forward[0] == pytest.approx(1 / 1.02)


def test_encoder_counts_whole_ticks_and_never_accumulates_their_error():
    config = OdometryConfig.perfect(ticks_per_rev=100, wheel_radius=0.05)
    tick = config.tick
    odo = diff_robots(config, 1)
    total = 0.0
    for _ in range(400):
        reading = odo.step([0.37 * tick], [0.0], 1.0)  # a third of a tick a step
        assert reading.d_forward[0] / tick == pytest.approx(round(reading.d_forward[0] / tick))
        total += reading.d_forward[0]
    assert abs(total - 148 * tick) < tick
    assert reading.pose[0, 0] == pytest.approx(total)


def test_car_steering_sensor_bias_resolution_and_wheelbase():
    bias = math.radians(0.5)
    odo = cars(OdometryConfig.perfect(steer_bias=bias), 1)
    reading = odo.step([1.0], [0.0], 0.5)  # straight ahead
    assert reading.steer[0] == pytest.approx(bias)
    assert reading.d_theta[0] == pytest.approx(0.5 * math.tan(bias) / 0.3)  # a bias turns it steadily
    config = OdometryConfig.perfect(steer_ticks_per_rev=4096)
    reading = cars(config, 1).step([1.0], [1.0], 0.1)
    assert reading.steer[0] / config.steer_lsb == pytest.approx(round(reading.steer[0] / config.steer_lsb))
    assert reading.steer[0] == pytest.approx(math.atan(0.3 * 1.0 / 1.0), abs=config.steer_lsb / 2)
    longer = cars(OdometryConfig.perfect(wheelbase_ratio=1.05), 1)
    assert longer.step([1.0], [2.0], 0.1).d_theta[0] == pytest.approx(0.2 * 1.05)
    noisy = cars(OdometryConfig.perfect(steer_noise=0.01), 3000)
    steer = noisy.step(np.ones(3000), np.zeros(3000), 0.1, steer=np.full(3000, 0.2)).steer
    assert np.std(steer) == pytest.approx(0.01, rel=0.1) and np.mean(steer) == pytest.approx(0.2, abs=1e-3)


def test_a_slow_car_holds_its_steering():
    odo = cars(OdometryConfig.perfect(), 1)
    odo.step([1.0], [1.0], 0.1)
    held = odo.step([0.0], [0.0], 0.1).steer[0]
    assert held == pytest.approx(math.atan(0.3))


def test_same_seed_same_readings_and_reset():
    def run(seed):
        odo = diff_robots(OdometryConfig.typical(), 3, seed=seed)
        for k in range(50):
            reading = odo.step([0.2, 0.1, -0.1], [0.1 * k % 1, -0.3, 0.2], 0.1)
        return reading.pose

    assert np.array_equal(run(5), run(5))
    assert not np.array_equal(run(5), run(6))
    odo = diff_robots(OdometryConfig.typical(), 2)
    odo.step([1.0, 1.0], [0.0, 0.0], 1.0)
    odo.reset([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    assert np.array_equal(odo.pose, [[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])


# numpy's own tan and arctan are vectorised (AVX-512) versions that differ from the C library's
# in the last bit of some results; the kernels use the C library's, so the oracle does too.
libm_tan = np.vectorize(math.tan, otypes=[float])
libm_atan = np.vectorize(math.atan, otypes=[float])


class ReferenceOdometry:
    """Wheel odometry in numpy, whole arrays at a time: the oracle the compiled kernel is checked by."""

    FIELDS = ("diameter_ratio", "scale", "track_ratio", "wheelbase_ratio", "slip_variance", "tick")
    FIELDS += ("steer_lsb", "steer_noise", "steer_bias")

    def __init__(self, configs, rng, fleet):
        self.col = {k: np.array([getattr(c, k) for c in configs], dtype=float) for k in self.FIELDS}
        self.rng, self.car, self.diff = rng, fleet.is_ackermann, ~fleet.is_ackermann
        self.track, self.base = fleet.track_width, fleet.wheelbase
        self.travel = np.zeros((len(configs), 2))  # a diff drive's wheels; a car's rear axle in column 0
        self.true_steer = np.zeros(len(configs))
        self.pose = np.zeros((len(configs), 3))

    def encoders(self, rows, ground, z, gain):
        """The errors of the encoders of ``rows`` (columns of ``ground``) reading travels ``ground``."""
        slip = np.sqrt(self.col["slip_variance"][rows, None] * np.abs(ground)) * z
        read = (ground + slip) * gain
        err = ground * (gain - 1.0) + slip * gain
        tick = self.col["tick"][rows, None]
        wheels = slice(0, ground.shape[1])
        travel = self.travel[rows, wheels]
        safe = np.where(tick > 0, tick, 1.0)
        counted = (np.floor((travel + read) / safe) - np.floor(travel / safe)) * safe - read
        self.travel[rows, wheels] += read
        return np.where(tick > 0, err + counted, err)

    def step(self, v, omega, dt):
        col, car, diff = self.col, self.car, self.diff
        distance, turn = v * dt, omega * dt
        z = self.rng.standard_normal((len(v), 2))
        err_d, err_turn, steer = np.zeros(len(v)), np.zeros(len(v)), np.full(len(v), np.nan)
        # diff drives: both wheels, the turn over the track they believe
        e_d, e_s, lever = col["diameter_ratio"][diff], col["scale"][diff], 0.5 * self.track[diff]
        gain = np.stack([(e_d + 1.0) / (2.0 * e_s), (e_d + 1.0) / (2.0 * e_s * e_d)], axis=1)
        ground = np.stack([distance[diff] + turn[diff] * -lever, distance[diff] + turn[diff] * lever], axis=1)
        err = self.encoders(diff, ground, z[diff], gain)
        err_d[diff] = 0.5 * (err[:, 0] + err[:, 1])
        believed = self.track[diff] / col["track_ratio"][diff]
        err_turn[diff] = turn[diff] * (col["track_ratio"][diff] - 1.0) + (err[:, 1] - err[:, 0]) / believed
        # cars: the rear axle, the steering sensor, the turn over the wheelbase they believe
        moving = car & (np.abs(v) > 1e-3)
        self.true_steer[moving] = libm_atan(self.base[moving] * omega[moving] / v[moving])
        err_d[car] = self.encoders(car, distance[car, None], z[car, :1], 1.0 / col["scale"][car, None])[:, 0]
        sensed = self.true_steer[car] + col["steer_bias"][car] + col["steer_noise"][car] * z[car, 1]
        lsb = col["steer_lsb"][car]
        steer[car] = np.where(lsb > 0, np.rint(sensed / np.where(lsb > 0, lsb, 1.0)) * lsb, sensed)
        implied = (
            (distance[car] + err_d[car])
            * libm_tan(steer[car])
            / (self.base[car] / col["wheelbase_ratio"][car])
        )
        err_turn[car] = implied - distance[car] * libm_tan(self.true_steer[car]) / self.base[car]
        d_forward, d_theta = distance + err_d, turn + err_turn
        self.pose = unicycle_step(self.pose, d_forward, d_theta, 1.0)
        return self.pose, d_forward, d_theta, steer


def test_the_compiled_odometry_equals_the_numpy_reference_bit_for_bit():
    fleet = Fleet(
        [DiffDriveLimits(), AckermannLimits(), DiffDriveLimits(track_width=0.16), AckermannLimits()] * 2
    )
    configs = [OdometryConfig.typical(), OdometryConfig.perfect(ticks_per_rev=64)] * 4
    odo = WheelOdometry.for_fleet(fleet, configs, np.random.default_rng(8))
    reference = ReferenceOdometry(configs, np.random.default_rng(8), fleet)
    rng = np.random.default_rng(9)
    for _ in range(400):
        v, omega = rng.uniform(-1.0, 1.0, 8), rng.uniform(-2.0, 2.0, 8)
        v[rng.random(8) < 0.1] = 0.0  # a car held at rest keeps its steering
        reading = odo.step(v, omega, 0.01)
        pose, d_forward, d_theta, steer = reference.step(v, omega, 0.01)
        assert np.array_equal(reading.d_forward, d_forward) and np.array_equal(reading.d_theta, d_theta)
        assert np.array_equal(reading.steer, steer, equal_nan=True)
        assert np.array_equal(reading.pose, pose)
