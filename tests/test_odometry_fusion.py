"""The odometry + IMU complementary filter: exact on arcs, bias learnt, against the simulated sensors."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.odometry_fusion import GYRO_HEADING, FusionBank, FusionConfig
from swarm.sim.imu import ImuArray, ImuConfig
from swarm.sim.kinematics import unicycle_step
from swarm.sim.odometry import OdometryConfig, WheelOdometry


def one(pose0=(0.0, 0.0, 0.0), speed0=0.0, yaw_rate0=0.0, config=None):
    """A bank of one robot's filter."""
    return FusionBank([pose0], speed0=[speed0], yaw_rate0=[yaw_rate0], config=config)


def arc_pose(pose0, v, omega, t):
    """The true pose after ``t`` s on the arc ``(v, omega)`` from ``pose0`` (the arc's exact chord)."""
    x, y, h = pose0
    turn = omega * t
    half = turn / 2  # zero for a subnormal turn too (5e-324 / 2): then the chord is the arc
    chord = v * t * (math.sin(half) / half if half else 1.0)
    return np.array([x + chord * math.cos(h + half), y + chord * math.sin(h + half), h + turn])


def imu_sample(pose0, v, omega, t_prev, t):
    """What an ideal sensor reports at ``t``: the mean acceleration since ``t_prev``, body frame at ``t``."""
    h0, h1 = pose0[2] + omega * t_prev, pose0[2] + omega * t
    dv = v * np.array([math.cos(h1) - math.cos(h0), math.sin(h1) - math.sin(h0)]) / (t - t_prev)
    c, s = math.cos(h1), math.sin(h1)
    return np.array([c * dv[0] + s * dv[1], c * dv[1] - s * dv[0]]), omega


def events(duration, imu_period, odo_period):
    """Both streams' sample times, merged in time order (odometry first at a tie)."""
    imu = [("imu", k * imu_period) for k in range(1, int(duration / imu_period + 1e-9) + 1)]
    odo = [("odo", k * odo_period) for k in range(1, int(duration / odo_period + 1e-9) + 1)]
    return sorted(odo + imu, key=lambda e: (round(e[1], 9), e[0] == "imu"))


def run(pose0, v, omega, duration, imu_period, odo_period, gyro_bias=0.0, fusion=None):
    """Drive the arc, feed ideal sensors (plus a gyro bias); yield (event, estimate, truth)."""
    fusion = one(pose0, speed0=v, yaw_rate0=omega) if fusion is None else fusion
    last = {"imu": 0.0, "odo": 0.0}
    for kind, t in events(duration, imu_period, odo_period):
        dt = t - last[kind]
        if kind == "odo":
            fusion.push_odometry(t, [v * dt], [omega * dt])
        else:
            accel, gyro = imu_sample(pose0, v, omega, last[kind], t)
            fusion.push_imu(t, [accel], [gyro + gyro_bias])
        last[kind] = t
        yield kind, fusion.state(0), arc_pose(pose0, v, omega, t)


@settings(max_examples=40, deadline=None)
@given(
    pose0=st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-3.2, 3.2)),
    v=st.floats(-1.0, 1.5),
    omega=st.floats(-1.5, 1.5),
    imu_period=st.sampled_from([0.02, 0.05, 0.1]),
    odo_period=st.sampled_from([0.01, 0.03, 0.05, 0.1]),
)
def test_perfect_inputs_reproduce_the_arc(pose0, v, omega, imu_period, odo_period):
    for _, state, truth in run(pose0, v, omega, 2.0, imu_period, odo_period):
        assert np.abs(state.pose - truth).max() < 1e-9
        assert abs(state.speed - v) < 1e-9
        assert abs(state.vx - v * math.cos(truth[2])) + abs(state.vy - v * math.sin(truth[2])) < 1e-9
    assert state.gyro_bias == pytest.approx(0.0, abs=1e-9) and state.yaw_rate == pytest.approx(omega)


@settings(max_examples=25, deadline=None)
@given(
    v=st.floats(0.1, 1.0),
    omega=st.floats(-1.0, 1.0),
    bias=st.floats(0.005, 0.05).flatmap(lambda b: st.sampled_from([b, -b])),
)
def test_with_a_gyro_bias_the_heading_drifts_less_than_gyro_integration(v, omega, bias):
    duration = 20.0
    *_, (_, state, truth) = run((0.0, 0.0, 0.0), v, omega, duration, 0.1, 0.05, gyro_bias=bias)
    gyro_only = abs(bias) * duration  # integrating the biased gyro alone
    assert abs(state.theta - truth[2]) < 0.05 * gyro_only
    assert state.gyro_bias == pytest.approx(bias, abs=0.1 * abs(bias))


def test_odometry_alone_is_dead_reckoning():
    fusion = one((1.0, 2.0, 0.5))
    pose = np.array([1.0, 2.0, 0.5])
    rng = np.random.default_rng(0)
    for k in range(1, 101):
        d, turn = rng.uniform(-0.05, 0.1), rng.uniform(-0.1, 0.1)
        fusion.push_odometry(k * 0.05, [d], [turn])
        pose = unicycle_step(pose, d, turn, 1.0)
    assert fusion.state(0).pose == pytest.approx(pose, abs=1e-12)


def test_without_heading_increments_the_gyro_steers():
    pose0 = (0.0, 0.0, 0.0)
    fusion = one(pose0, speed0=0.5, yaw_rate0=0.4)
    last = 0.0
    for kind, t in events(5.0, 0.1, 0.05):
        if kind == "odo":
            fusion.push_odometry(t, [0.5 * 0.05])  # a car with no steering sensor
        else:
            accel, gyro = imu_sample(pose0, 0.5, 0.4, last, t)
            fusion.push_imu(t, [accel], [gyro])
            last = t
    assert fusion.state(0).pose == pytest.approx(arc_pose(pose0, 0.5, 0.4, 5.0), abs=1e-6)


def test_bad_pushes_are_refused_and_leave_the_bank_as_it_was():
    fusion = FusionBank([(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)])
    fusion.push_odometry(1.0, [0.1, 0.1], [0.0, 0.0])
    before = fusion.table.copy()
    with pytest.raises(ValueError, match="row 0 refused: time went backwards"):
        fusion.push_imu(0.5, [[0.0, 0.0]] * 2, [0.0, 0.0])
    with pytest.raises(ValueError, match="row 0 refused: the sample covers no time"):
        fusion.push_odometry(1.0, [0.1, 0.1], [0.0, 0.0])
    with pytest.raises(ValueError, match="row 1 refused: a reading is not a finite number"):
        fusion.push_imu(2.0, [[0.0, 0.0]] * 2, [0.0, float("nan")])
    with pytest.raises(ValueError, match="not a finite number"):
        fusion.push_odometry(float("inf"), [0.1, 0.1], [0.0, 0.0])
    with pytest.raises(ValueError):
        fusion.push_imu(2.0, [0.0, 0.0, 9.8], [0.0, 0.0])  # not two (ax, ay) rows
    with pytest.raises(ValueError, match="the bank has no such row"):
        fusion.push_odometry(2.0, [0.1], [0.0], rows=[2])
    with pytest.raises(ValueError, match="the bank has no such row"):
        fusion.estimates([-1])
    with pytest.raises(ValueError, match=r"rows must be in 0\.\.1"):
        fusion.start([5], [(0.0, 0.0, 0.0)], 3.0)
    assert np.array_equal(
        fusion.table, before, equal_nan=True
    )  # a refused push changed no row, not even the good one
    with pytest.raises(ValueError, match="heading_tau"):
        FusionConfig(heading_tau=0.0)
    with pytest.raises(ValueError, match="poses0"):
        FusionBank([(0.0, 0.0)])


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(2, 6),
    config=st.sampled_from([FusionConfig(), FusionConfig(heading_tau=5.0, estimate_accel_bias=False)]),
)
def test_a_bank_of_many_rows_is_each_robot_alone_bit_for_bit(seed, n, config):
    """What hosting many robots in one bank rests on: a row's estimate depends on its own pushes
    only, whichever rows a push names and in what order."""
    rng = np.random.default_rng(seed)
    poses0 = rng.uniform(-3, 3, (n, 3))
    speeds = rng.uniform(-0.5, 1.0, n)
    bank = FusionBank(poses0, speed0=speeds, config=config, readings=poses0)
    alone = [
        FusionBank(poses0[i : i + 1], speed0=speeds[i : i + 1], config=config, readings=poses0[i : i + 1])
        for i in range(n)
    ]
    readings = poses0.copy()
    for k in range(1, 60):
        t = 0.02 * k
        rows = rng.permutation(n)[: rng.integers(1, n + 1)]  # some robots, in any order
        kind = rng.integers(3)
        if kind == 0:
            accel, gyro = rng.normal(0, 1, (len(rows), 2)), rng.normal(0, 0.5, len(rows))
            bank.push_imu(t, accel, gyro, rows)
            for j, r in enumerate(rows):
                alone[r].push_imu(t, accel[j : j + 1], gyro[j : j + 1])
        elif kind == 1:
            d, turn = rng.uniform(-0.02, 0.03, len(rows)), rng.uniform(-0.02, 0.02, len(rows))
            bank.push_odometry(t, d, turn, rows)
            for j, r in enumerate(rows):
                alone[r].push_odometry(t, d[j : j + 1], turn[j : j + 1])
        else:
            readings[rows] += rng.uniform(-0.02, 0.02, (len(rows), 3))
            bank.push_readings(t, readings[rows], rows)
            for r in rows:
                alone[r].push_readings(t, readings[r : r + 1])
    for i in range(n):
        assert np.array_equal(bank.table[i], alone[i].table[0], equal_nan=True)
        assert np.array_equal(bank.estimates([i]), alone[i].estimates())


def test_a_reading_is_the_travel_along_the_mean_heading_and_a_stale_one_is_no_news():
    reading = np.array([[1.0, 2.0, 0.3]])
    by_readings = FusionBank(reading, readings=reading)
    by_increments = FusionBank(reading)
    for k, (dx, dy, dth) in enumerate([(0.05, 0.01, 0.02), (0.0, 0.04, -0.01), (-0.03, 0.02, 0.05)], 1):
        mid = reading[0, 2] + 0.5 * dth
        reading = reading + np.array([dx, dy, dth])
        by_readings.push_readings(0.1 * k, reading)
        by_readings.push_readings(0.1 * k, reading + 1.0)  # the same moment again: no news
        by_increments.push_odometry(0.1 * k, [dx * math.cos(mid) + dy * math.sin(mid)], [dth])
    assert by_readings.estimates() == pytest.approx(by_increments.estimates(), abs=1e-14)


def test_with_the_simulated_sensors_the_fused_heading_follows_odometry_and_learns_the_gyro_bias():
    """A leader on a 2 m circle with an MPU-6050-like IMU and typical TurtleBot3-class odometry.

    The gyro's zero-rate offset turns its integrated heading by radians in a minute;
    the odometry's heading is off by its E_b (1 %) of every turn but has no bias. The
    fused heading keeps the odometry's low-frequency heading, learns the offset, and
    is far better than the gyro alone.
    """
    dt, duration, v, omega = 0.02, 40.0, 0.3, 0.15
    seed = np.random.default_rng(2024)
    imu = ImuArray(ImuConfig.datasheet(gyro_bias_tolerance=math.radians(5.0)), 1, seed)
    odo = WheelOdometry(
        OdometryConfig.typical(), seed, is_ackermann=[False], track_width=[0.16], wheelbase=[np.nan]
    )
    fusion = one(speed0=v, config=FusionConfig(heading_tau=5.0))
    pose = np.zeros((1, 3))
    gyro_heading, travelled = 0.0, np.zeros(2)
    for k in range(round(duration / dt) + 1):
        t = k * dt
        if k:
            reading = odo.step([v], [omega], dt)  # the wheels over (t − dt, t]
            travelled += (reading.d_forward[0], reading.d_theta[0])
            pose = unicycle_step(pose, np.array([v]), np.array([omega]), dt)
        heading = pose[0, 2]
        sample = imu.update(t, v * np.array([[math.cos(heading), math.sin(heading)]]), [heading], [omega])
        if k and k % 2 == 0:  # odometry at 25 Hz
            fusion.push_odometry(t, [travelled[0]], [travelled[1]])
            travelled[:] = 0.0
        if sample is not None:
            fusion.push_imu(t, sample.accel[:1], sample.gyro[:1])
            gyro_heading += float(sample.gyro[0]) * imu.configs[0].period
    state = fusion.state(0)
    assert state.t == pytest.approx(duration)
    fused = abs(state.theta - pose[0, 2])
    odometry = abs(reading.pose[0, 2] - pose[0, 2])
    gyro = abs(gyro_heading - pose[0, 2])
    assert gyro > 5 * fused
    assert fused < 1.5 * odometry + 0.02
    assert state.gyro_bias == pytest.approx(imu.gyro_bias[0], abs=0.01)
    assert state.speed == pytest.approx(v, abs=0.02)


def test_the_compiled_kernels_load_where_they_are_needed_before_any_clock():
    """In one fresh interpreter: the command's parser and the scenarios import no numba; a run of a
    scenario without the range-and-bearing sensor (experiment1) never loads the sensor's kernels;
    an agent process has its pursuit's and its stream's kernels before its clock starts (with
    leadership its robot may first follow mid-run), if its robot fuses its odometry, the
    filters', and with front handovers the assignment solver (scipy.optimize, which nothing
    else imports: it costs every command a few tenths of a second); a world process of a
    scenario with the sensor (relay) has the sensor's (on a fresh install compiling them takes
    seconds, which a real-time robot or a paced world must not spend at its first reading)."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from pathlib import Path\n"
        "from swarm.cli.main import build_parser\n"
        "build_parser()\n"
        "assert 'numba' not in sys.modules, 'the parser loaded numba'\n"
        "from swarm.scenario import spec\n"
        "from swarm.procs.agent import AgentProcess\n"
        "AgentProcess(spec.load('relay'), 1)\n"
        "assert 'agents.fusion_kernels' in sys.modules, 'the agent left its kernels for later'\n"
        "assert 'agents.pursuit_kernels' in sys.modules, 'the agent left its pursuit for later'\n"
        "assert 'agents.stream_kernels' in sys.modules, 'the agent left its stream for later'\n"
        "assert 'scipy.optimize' not in sys.modules, 'the solver loaded without front handovers'\n"
        "AgentProcess(spec.load('relay', ['formation.handover=front']), 1)\n"
        "assert 'scipy.optimize' in sys.modules, 'the agent left its front plans\\' solver for later'\n"
        "from swarm.run.runner import Run\n"
        "run = Run(spec.load('experiment1', ['comms.transport=local']), Path('unused'))\n"
        "run.step()\n"
        "run.close()\n"
        "assert 'swarm.sim.sight_kernels' not in sys.modules, 'the sensor loaded without a sensor'\n"
        "from swarm.procs.world import WorldProcess\n"
        "WorldProcess(spec.load('relay'), Path('unused'))\n"
        "assert 'swarm.sim.sight_kernels' in sys.modules, 'the world left its kernels for later'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), robots=st.integers(1, 5))
def test_seats_on_one_bank_with_staged_readings_are_banks_of_their_own_bit_for_bit(seed, robots):
    """What hosting brains' estimators on one bank rests on (agents.hosting.FlockHost.estimator):
    each robot takes two rows of a shared bank, stages its readings there, and reads and restarts
    its rows whenever it likes, in any interleaving with the others; a robot with a bank of its own
    pushes the same readings at once. Every row ends with the same bits, and every read between
    gives the same numbers (the shared bank takes what is staged before any read or change)."""
    rng = np.random.default_rng(seed)
    shared = FusionBank(config=GYRO_HEADING)
    alone = [FusionBank(config=GYRO_HEADING) for _ in range(robots)]
    seats = [shared.take(2) for _ in range(robots)]
    own = [bank.take(2) for bank in alone]
    readings = rng.uniform(-3, 3, (robots, 3))
    t = np.zeros(robots)  # each robot's own clock: they need not read at the same moments
    for robot in range(robots):
        pose = [(0.0, 0.0, 0.0), readings[robot]]
        for bank, rows in ((shared, seats[robot]), (alone[robot], own[robot])):
            bank.start(rows, pose, 0.0, [0.3, 0.3], readings=[readings[robot]] * 2)
    assert shared.started().all() and not FusionBank(config=GYRO_HEADING).started().size
    for _ in range(200):
        robot = int(rng.integers(robots))
        shared_rows, own_rows = seats[robot], own[robot]
        kind = rng.choice(["reading", "reading", "reading", "imu", "read", "restart", "same moment"])
        if kind in ("reading", "same moment"):
            if kind == "reading":
                t[robot] += float(rng.choice([0.01, 0.02, 0.1]))
                readings[robot] += rng.uniform(-0.02, 0.02, 3)
            shared.stage_reading(t[robot], readings[robot], shared_rows)  # a second one for a staged row
            alone[robot].push_readings(t[robot], [readings[robot]] * 2, own_rows)
        elif kind == "imu":
            t[robot] += 0.05
            accel, gyro = rng.normal(0, 1, (2, 2)), np.full(2, rng.normal(0, 0.5))
            shared.push_imu(t[robot], accel, gyro, shared_rows)
            alone[robot].push_imu(t[robot], accel, gyro, own_rows)
        elif kind == "read":
            assert np.array_equal(shared.estimates(shared_rows), alone[robot].estimates(own_rows))
        else:  # its NAV row restarts where it takes the lead
            pose, speed = rng.uniform(-1, 1, (1, 3)), rng.uniform(0, 1, 1)
            shared.start(shared_rows[:1], pose, t[robot], speed, readings=[readings[robot]])
            alone[robot].start(own_rows[:1], pose, t[robot], speed, readings=[readings[robot]])
    everyone = np.concatenate(seats)
    poses = shared.poses(everyone)  # all robots' rows in one call
    for robot in range(robots):
        assert np.array_equal(shared.table[seats[robot]], alone[robot].table[own[robot]], equal_nan=True)
        assert np.array_equal(poses[2 * robot : 2 * robot + 2], alone[robot].poses(own[robot]))


def test_a_staged_reading_is_refused_as_a_pushed_one_is():
    bank = FusionBank(config=GYRO_HEADING)
    rows = bank.take(2)
    assert not bank.started(rows).any()
    bank.start(rows, np.zeros((2, 3)), 1.0, readings=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="not a finite number"):
        bank.stage_reading(2.0, [0.0, float("nan"), 0.0], rows)
    with pytest.raises(ValueError, match="three numbers"):
        bank.stage_reading(2.0, [0.0, 0.0], rows)
    with pytest.raises(ValueError, match="the bank has no such row"):
        bank.stage_reading(2.0, [0.0, 0.0, 0.0], [2])
    bank.push_imu(3.0, np.zeros((2, 2)), np.zeros(2), rows)
    before = bank.table.copy()
    bank.stage_reading(2.0, [0.1, 0.0, 0.0], rows)  # before the sample: refused when taken
    with pytest.raises(ValueError, match=r"reading at 2\.0 for row 0 refused: time went backwards"):
        bank.poses(rows)
    assert np.array_equal(bank.table, before, equal_nan=True)  # and not taken, nor staged any more
