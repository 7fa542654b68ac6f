"""The odometry + IMU complementary filter: exact on arcs, bias learnt, against the simulated sensors."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.odometry_fusion import FusionConfig, OdometryFusion
from swarm.sim.imu import ImuArray, ImuConfig
from swarm.sim.kinematics import unicycle_step
from swarm.sim.odometry import OdometryConfig, WheelOdometry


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
    fusion = OdometryFusion(pose0, speed0=v, yaw_rate0=omega) if fusion is None else fusion
    last = {"imu": 0.0, "odo": 0.0}
    for kind, t in events(duration, imu_period, odo_period):
        dt = t - last[kind]
        if kind == "odo":
            fusion.push_odometry(t, v * dt, omega * dt)
        else:
            accel, gyro = imu_sample(pose0, v, omega, last[kind], t)
            fusion.push_imu(t, accel, gyro + gyro_bias)
        last[kind] = t
        yield kind, fusion.state(), arc_pose(pose0, v, omega, t)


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
    fusion = OdometryFusion((1.0, 2.0, 0.5))
    pose = np.array([1.0, 2.0, 0.5])
    rng = np.random.default_rng(0)
    for k in range(1, 101):
        d, turn = rng.uniform(-0.05, 0.1), rng.uniform(-0.1, 0.1)
        fusion.push_odometry(k * 0.05, d, turn)
        pose = unicycle_step(pose, d, turn, 1.0)
    assert fusion.state().pose == pytest.approx(pose, abs=1e-12)


def test_without_heading_increments_the_gyro_steers():
    pose0 = (0.0, 0.0, 0.0)
    fusion = OdometryFusion(pose0, speed0=0.5, yaw_rate0=0.4)
    last = 0.0
    for kind, t in events(5.0, 0.1, 0.05):
        if kind == "odo":
            fusion.push_odometry(t, 0.5 * 0.05)  # a car with no steering sensor
        else:
            fusion.push_imu(t, *imu_sample(pose0, 0.5, 0.4, last, t))
            last = t
    assert fusion.state().pose == pytest.approx(arc_pose(pose0, 0.5, 0.4, 5.0), abs=1e-6)


def test_bad_pushes_are_refused():
    fusion = OdometryFusion()
    fusion.push_odometry(1.0, 0.1, 0.0)
    with pytest.raises(ValueError, match="backwards"):
        fusion.push_imu(0.5, [0.0, 0.0], 0.0)
    with pytest.raises(ValueError, match="no time"):
        fusion.push_odometry(1.0, 0.1, 0.0)
    with pytest.raises(ValueError, match="accel_body"):
        fusion.push_imu(2.0, [0.0, 0.0, 9.8], 0.0)
    with pytest.raises(ValueError, match="gyro_z"):
        fusion.push_imu(2.0, [0.0, 0.0], float("nan"))
    with pytest.raises(ValueError, match="heading_tau"):
        FusionConfig(heading_tau=0.0)
    with pytest.raises(ValueError, match="pose0"):
        OdometryFusion((0.0, 0.0))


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
    fusion = OdometryFusion(speed0=v, config=FusionConfig(heading_tau=5.0))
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
            fusion.push_odometry(t, *travelled)
            travelled[:] = 0.0
        if sample is not None:
            fusion.push_imu(t, sample.accel[0], float(sample.gyro[0]))
            gyro_heading += float(sample.gyro[0]) * imu.configs[0].period
    state = fusion.state()
    assert state.t == pytest.approx(duration)
    fused = abs(state.theta - pose[0, 2])
    odometry = abs(reading.pose[0, 2] - pose[0, 2])
    gyro = abs(gyro_heading - pose[0, 2])
    assert gyro > 5 * fused
    assert fused < 1.5 * odometry + 0.02
    assert state.gyro_bias == pytest.approx(imu.gyro_bias[0], abs=0.01)
    assert state.speed == pytest.approx(v, abs=0.02)
