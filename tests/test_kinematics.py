"""Kinematic limits: hand-computed answers, limits hold every step, vectorisation changes nothing."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm.sim.kinematics import (
    STEER_HOLD_SPEED,
    AckermannLimits,
    DiffDriveLimits,
    Fleet,
    ackermann_steer,
    ackermann_yaw_rate,
    diff_drive_twist,
    diff_drive_wheels,
    unicycle_step,
)

DT = 0.01
EPS = 1e-12

diff_limits = st.builds(
    DiffDriveLimits,
    track_width=st.floats(0.05, 1.0),
    max_wheel_speed=st.floats(0.1, 3.0),
    max_wheel_accel=st.floats(0.1, 10.0),
)
car_limits = st.builds(
    AckermannLimits,
    wheelbase=st.floats(0.05, 1.0),
    max_steer=st.floats(0.05, 1.5),
    max_steer_rate=st.floats(0.1, 10.0),
    max_speed=st.floats(0.1, 3.0),
    min_speed=st.floats(-3.0, 0.0),
    max_accel=st.floats(0.1, 10.0),
)


STEPS = st.integers(1, 150)


def commands(n, steps=STEPS):
    """Desired twists far beyond any robot's limits, and some near zero."""
    values = st.one_of(st.floats(-30.0, 30.0), st.floats(-2e-3, 2e-3), st.just(0.0))
    return steps.flatmap(lambda k: arrays(np.float64, (k, 2, n), elements=values))


def run(fleet, cmds):
    """Step the fleet through ``cmds`` (steps, 2, n); return every step's twist and state."""
    out = []
    for cmd_v, cmd_omega in cmds:
        v, omega = fleet.step(cmd_v, cmd_omega, DT)
        out.append((v, omega, fleet.wheels.copy(), fleet.speed.copy(), fleet.steer.copy()))
    return out


def test_hand_computed_diff_drive_twist():
    v, omega = diff_drive_twist(0.5, 1.0, 0.3)
    assert float(v) == 0.75
    assert float(omega) == pytest.approx(1.6667, abs=1e-4)
    left, right = diff_drive_wheels(0.75, 0.5 / 0.3, 0.3)
    assert (float(left), float(right)) == pytest.approx((0.5, 1.0))


def test_fleet_reaches_the_hand_computed_wheel_speeds():
    fleet = Fleet([DiffDriveLimits()])
    for _ in range(60):  # the right wheel needs 1.0 / (2 m/s² · 0.01 s) = 50 steps
        v, omega = fleet.step([0.75], [0.5 / 0.3], DT)
    assert fleet.wheels[0] == pytest.approx([0.5, 1.0])
    assert v[0] == pytest.approx(0.75)
    assert omega[0] == pytest.approx(1.6667, abs=1e-4)


def test_diff_drive_turns_in_place_and_saturates_at_its_yaw_rate():
    fleet = Fleet([DiffDriveLimits()])
    for _ in range(50):
        v, omega = fleet.step([0.0], [2.0], DT)
    assert v[0] == 0.0 and omega[0] == pytest.approx(2.0)
    assert fleet.wheels[0] == pytest.approx([-0.3, 0.3])
    for _ in range(100):
        v, omega = fleet.step([0.0], [100.0], DT)
    assert v[0] == 0.0 and omega[0] == pytest.approx(DiffDriveLimits().max_yaw_rate)


def test_diff_drive_keeps_the_curvature_when_saturated_and_while_accelerating():
    fleet = Fleet([DiffDriveLimits()])
    for step in range(200):
        v, omega = fleet.step([3.0], [4.0], DT)  # wheels (2.4, 3.6): far beyond 1 m/s
        assert omega[0] / v[0] == pytest.approx(4.0 / 3.0), step
    assert max(abs(fleet.wheels[0])) == pytest.approx(1.0)


def test_car_steers_to_the_hand_computed_angle():
    fleet = Fleet([AckermannLimits()])
    for _ in range(100):
        v, omega = fleet.step([1.0], [1.0], DT)  # r = 1 m > 0.524 m: reachable
    assert fleet.steer[0] == pytest.approx(math.atan(0.3))
    assert v[0] == pytest.approx(1.0) and omega[0] == pytest.approx(1.0)
    assert float(ackermann_yaw_rate(1.0, math.atan(0.3), 0.3)) == pytest.approx(1.0)


def test_car_reverses_with_the_sign_of_the_yaw_rate_kept():
    fleet = Fleet([AckermannLimits()])
    for _ in range(100):
        v, omega = fleet.step([-0.5], [0.5], DT)
    assert v[0] == pytest.approx(-0.5) and omega[0] == pytest.approx(0.5)
    assert fleet.steer[0] < 0
    assert float(ackermann_steer(-0.5, 0.5, 0.3)) == pytest.approx(fleet.steer[0])


def test_car_holds_its_steering_target_when_asked_to_turn_on_the_spot():
    fleet = Fleet([AckermannLimits()])
    for _ in range(10):
        fleet.step([0.5], [1.0], DT)
    target = fleet.steer_target[0]
    for _ in range(50):
        v, omega = fleet.step([0.0], [5.0], DT)
    assert fleet.steer_target[0] == target and fleet.steer[0] == pytest.approx(target)
    assert v[0] == 0.0 and omega[0] == 0.0  # at rest a car does not turn


def test_min_turning_radius():
    car = AckermannLimits(wheelbase=0.5, max_steer=math.pi / 4)
    assert car.min_turning_radius == pytest.approx(0.5)
    fleet = Fleet([DiffDriveLimits(), car])
    assert fleet.min_turning_radius.tolist() == pytest.approx([0.0, 0.5])
    assert fleet.max_speed.tolist() == [1.0, 1.5]
    assert fleet.is_ackermann.tolist() == [False, True]
    assert fleet.n == 2


@settings(max_examples=40, deadline=None)
@given(car_limits, commands(1, st.integers(50, 300)))
def test_a_car_never_turns_tighter_than_its_minimum_radius(limits, cmds):
    fleet = Fleet([limits])
    for v, omega, *_ in run(fleet, cmds):
        # |v / ω| ≥ r, multiplied out: a subnormal ω would overflow the quotient
        assert abs(v[0]) >= limits.min_turning_radius * (1 - 1e-9) * abs(omega[0])


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.one_of(diff_limits, car_limits), min_size=1, max_size=6).flatmap(
        lambda lim: st.tuples(st.just(lim), commands(len(lim)))
    )
)
def test_rate_and_range_limits_hold_every_step(case):
    limits, cmds = case
    fleet = Fleet(limits)
    wheels, speed, steer = fleet.wheels.copy(), fleet.speed.copy(), fleet.steer.copy()
    d, c = ~fleet.is_ackermann, fleet.is_ackermann
    for v, _omega, new_wheels, new_speed, new_steer in run(fleet, cmds):
        wheel_step = (fleet.max_wheel_accel * DT)[:, None]
        assert np.all(np.abs(new_wheels - wheels)[d] <= wheel_step[d] * (1 + EPS))
        assert np.all(np.abs(new_wheels)[d] <= fleet.max_wheel_speed[d, None] * (1 + EPS))
        assert np.all(np.abs(new_steer - steer)[c] <= fleet.max_steer_rate[c] * DT * (1 + EPS) + EPS)
        assert np.all(np.abs(new_steer)[c] <= fleet.max_steer[c] * (1 + EPS))
        assert np.all(np.abs(new_speed - speed)[c] <= fleet.max_accel[c] * DT * (1 + EPS) + EPS)
        assert np.all((new_speed[c] <= fleet.max_speed[c]) & (new_speed[c] >= fleet.min_speed[c]))
        assert np.all(v <= fleet.max_speed * (1 + EPS)) and np.all(-v[d] <= fleet.max_speed[d] * (1 + EPS))
        wheels, speed, steer = new_wheels, new_speed, new_steer


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.one_of(diff_limits, car_limits), min_size=1, max_size=8).flatmap(
        lambda lim: st.tuples(st.just(lim), commands(len(lim), st.integers(1, 40)))
    )
)
def test_a_mixed_fleet_equals_one_robot_fleets(case):
    limits, cmds = case
    together = run(Fleet(limits), cmds)
    for i, item in enumerate(limits):
        alone = run(Fleet([item]), cmds[:, :, i : i + 1])
        for (v, omega, *_), (v1, omega1, *_) in zip(together, alone, strict=True):
            np.testing.assert_allclose([v[i], omega[i]], [v1[0], omega1[0]], rtol=1e-12, atol=1e-15)


def test_reset_puts_every_robot_at_rest():
    fleet = Fleet([DiffDriveLimits(), AckermannLimits()])
    for _ in range(20):
        fleet.step([1.0, 1.0], [1.0, 1.0], DT)
    fleet.reset()
    assert not fleet.wheels.any() and not fleet.speed.any() and not fleet.steer.any()
    v, omega = fleet.step(0.0, 0.0, DT)
    assert not v.any() and not omega.any()


def test_unicycle_step_is_exact_on_arcs_and_vectorised():
    pose = np.array([[1.0, 2.0, 0.3], [0.0, 0.0, -1.0]])
    v, omega = np.array([0.8, 1.2]), np.array([0.7, 0.0])
    one = unicycle_step(pose, v, omega, 1.0)
    many = pose
    for _ in range(1000):
        many = unicycle_step(many, v, omega, 1e-3)
    np.testing.assert_allclose(one, many, atol=1e-12)
    r = v[0] / omega[0]  # on the circle about the centre, which stays put
    centre = pose[0, :2] + r * np.array([-math.sin(0.3), math.cos(0.3)])
    assert np.hypot(*(one[0, :2] - centre)) == pytest.approx(r)
    assert one[1].tolist() == pytest.approx([1.2 * math.cos(-1.0), 1.2 * math.sin(-1.0), -1.0])
    assert unicycle_step(np.zeros((4, 5, 3)), 1.0, 1.0, 0.1).shape == (4, 5, 3)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: DiffDriveLimits(track_width=0.0), "track_width"),
        (lambda: DiffDriveLimits(max_wheel_speed=-1.0), "max_wheel_speed"),
        (lambda: DiffDriveLimits(max_wheel_accel=math.inf), "max_wheel_accel"),
        (lambda: AckermannLimits(wheelbase=-0.1), "wheelbase"),
        (lambda: AckermannLimits(max_steer=math.pi / 2), "below π/2"),
        (lambda: AckermannLimits(max_steer=0.0), "max_steer"),
        (lambda: AckermannLimits(max_steer_rate=0.0), "max_steer_rate"),
        (lambda: AckermannLimits(max_speed=0.0), "max_speed"),
        (lambda: AckermannLimits(min_speed=0.1), "min_speed"),
        (lambda: AckermannLimits(min_speed=math.nan), "min_speed"),
        (lambda: AckermannLimits(max_accel=0.0), "max_accel"),
    ],
)
def test_invalid_limits_are_refused(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_invalid_fleet_and_commands_are_refused():
    with pytest.raises(TypeError, match="robot 1"):
        Fleet([DiffDriveLimits(), "car"])
    fleet = Fleet([DiffDriveLimits(), AckermannLimits()])
    with pytest.raises(ValueError, match="shape"):
        fleet.step([1.0, 2.0, 3.0], [0.0, 0.0], DT)
    with pytest.raises(ValueError, match="finite"):
        fleet.step([math.nan, 0.0], [0.0, 0.0], DT)
    with pytest.raises(ValueError, match="dt"):
        fleet.step([0.0, 0.0], [0.0, 0.0], 0.0)


# numpy's own tan and arctan are vectorised (AVX-512) versions that differ from the C library's
# in the last bit of some results; the kernels use the C library's, so the oracle does too.
libm_tan = np.vectorize(math.tan, otypes=[float])
libm_atan = np.vectorize(math.atan, otypes=[float])


def reference_step(fleet, state, cmd_v, cmd_omega, dt):
    """The drive models in numpy, whole arrays at a time: the oracle the compiled kernel is checked by.

    ``state`` is ``(wheels, speed, steer, steer_target)`` before the step, as the fleet keeps
    it; returns the twists delivered and the state after, without touching the fleet.
    """
    wheels, speed, steer, target = (np.array(a, dtype=np.float64) for a in state)
    car, diff = fleet.is_ackermann, ~fleet.is_ackermann
    v_out, omega_out = np.zeros(fleet.n), np.zeros(fleet.n)
    # diff drives: target wheels, scaled into the speed box, the change scaled to the wheel acceleration
    half = 0.5 * cmd_omega[diff] * fleet.track_width[diff]
    goal = np.stack([cmd_v[diff] - half, cmd_v[diff] + half], axis=1)
    limit = fleet.max_wheel_speed[diff]
    goal = goal * (limit / np.maximum(np.abs(goal).max(axis=1), limit))[:, None]
    delta = goal - wheels[diff]
    step = fleet.max_wheel_accel[diff] * dt
    wheels[diff] += delta * (step / np.maximum(np.abs(delta).max(axis=1), step))[:, None]
    v_out[diff] = 0.5 * (wheels[diff, 0] + wheels[diff, 1])
    omega_out[diff] = (wheels[diff, 1] - wheels[diff, 0]) / fleet.track_width[diff]
    # cars: steer toward atan(L·ω/v) unless nearly stopped, rate-limit steering and speed
    moving = car & (np.abs(cmd_v) > STEER_HOLD_SPEED)
    wanted = libm_atan(fleet.wheelbase[moving] * cmd_omega[moving] / cmd_v[moving])
    target[moving] = np.clip(wanted, -fleet.max_steer[moving], fleet.max_steer[moving])
    d = fleet.max_steer_rate[car] * dt
    steer[car] = np.minimum(np.maximum(target[car], steer[car] - d), steer[car] + d)
    goal_speed = np.minimum(np.maximum(cmd_v[car], fleet.min_speed[car]), fleet.max_speed[car])
    d = fleet.max_accel[car] * dt
    speed[car] = np.minimum(np.maximum(goal_speed, speed[car] - d), speed[car] + d)
    v_out[car] = speed[car]
    omega_out[car] = speed[car] * libm_tan(steer[car]) / fleet.wheelbase[car]
    return (v_out, omega_out), (wheels, speed, steer, target)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.one_of(diff_limits, car_limits), min_size=1, max_size=8).flatmap(
        lambda lim: st.tuples(st.just(lim), commands(len(lim), st.integers(1, 60)))
    )
)
def test_the_compiled_drive_models_equal_the_numpy_reference_bit_for_bit(case):
    limits, cmds = case
    fleet = Fleet(limits)
    for cmd_v, cmd_omega in cmds:
        state = (fleet.wheels, fleet.speed, fleet.steer, fleet.steer_target)
        (v_ref, omega_ref), state_ref = reference_step(fleet, state, cmd_v, cmd_omega, DT)
        v, omega = fleet.step(cmd_v, cmd_omega, DT)
        assert np.array_equal(v, v_ref) and np.array_equal(omega, omega_ref)
        after = (fleet.wheels, fleet.speed, fleet.steer, fleet.steer_target)
        assert all(np.array_equal(a, b) for a, b in zip(after, state_ref, strict=True))
