"""The pursuit controller's compiled loop against the numpy code it replaced, bit for bit.

The reference below is :func:`agents.pursuit.pursuit_commands` as it was (commit 88c7d37): whole-array
numpy on ``k`` rows. The kernel (:func:`agents.pursuit_kernels.pursuit`) runs the same arithmetic one
robot at a time; it must give the same twists, to the bit, for robots of both kinds, parked, spinning,
looping round behind a car, backing into a slot that stopped.
"""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.pursuit import PursuitConfig, PursuitGains, pursuit_command, pursuit_commands
from agents.pursuit_kernels import COLUMNS, REVERSE_RADIUS, REVERSE_SLOT_SPEED


def reference_commands(pose, slot, slot_velocity, table):
    """``pursuit_commands`` as numpy computed it, from the gains' columns."""
    lookahead_s, min_lookahead, gain, max_speed, min_turning_radius, turn_in_place, heading_gain = table.T[:7]
    stop_radius = table[:, 7]
    turns_in_place = min_turning_radius == 0.0
    with np.errstate(divide="ignore"):
        max_curvature = 1.0 / min_turning_radius
    x, y, theta = pose[:, 0], pose[:, 1], pose[:, 2]
    cos, sin = np.cos(theta), np.sin(theta)
    ex, ey = slot[:, 0] - x, slot[:, 1] - y
    vx, vy = slot_velocity[:, 0], slot_velocity[:, 1]
    parked = (np.hypot(vx, vy) < 1e-3) & (np.hypot(ex, ey) < stop_radius)
    gx, gy = ex + vx * lookahead_s, ey + vy * lookahead_s
    distance = np.maximum(np.hypot(gx, gy), min_lookahead)
    alpha = np.arctan2(gy, gx) - theta
    alpha = np.arctan2(np.sin(alpha), np.cos(alpha))
    speed = np.minimum(np.maximum((vx * cos + vy * sin) + gain * (ex * cos + ey * sin), 0.0), max_speed)
    behind = np.abs(alpha) > np.pi / 2
    spin = turns_in_place & (np.abs(alpha) > turn_in_place)
    curvature = 2.0 * np.where(behind, np.sign(alpha), np.sin(alpha)) / distance
    limit = max_curvature
    curvature = np.minimum(np.maximum(curvature, -limit), limit)
    car_behind = behind & ~turns_in_place
    if car_behind.any():
        curvature = np.where(car_behind, np.copysign(limit, alpha), curvature)
        speed = np.where(car_behind, np.maximum(speed, 0.3 * max_speed), speed)
    v = np.where(parked | spin, 0.0, speed)
    omega = np.where(parked, 0.0, np.where(spin, heading_gain * alpha, speed * curvature))
    back = behind & ~parked & (np.hypot(vx, vy) < REVERSE_SLOT_SPEED) & (np.hypot(ex, ey) < REVERSE_RADIUS)
    if back.any():
        rear = np.arctan2(np.sin(alpha - np.pi), np.cos(alpha - np.pi))
        reverse = np.maximum(gain * (ex * cos + ey * sin), -max_speed)
        bend = np.minimum(
            np.maximum(2.0 * np.sin(rear) / np.maximum(np.hypot(ex, ey), min_lookahead), -limit), limit
        )
        v = np.where(back, reverse, v)
        omega = np.where(back, -reverse * bend, omega)
    return v, omega


def same_bits(a, b):
    """Equal to the bit, signed zeros included (``np.array_equal`` takes −0.0 for 0.0)."""
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


coordinate = st.floats(-20.0, 20.0, allow_nan=False)
near = st.floats(-1.5, 1.5, allow_nan=False)  # within reach of a slot: parking, backing into it
speed = st.sampled_from([0.0, -0.0, 1e-4, 0.03]) | st.floats(-1.5, 1.5, allow_nan=False)
heading = st.floats(-10.0, 10.0, allow_nan=False)
config = st.builds(
    PursuitConfig,
    lookahead_s=st.floats(0.05, 2.0),
    min_lookahead=st.floats(0.05, 1.0),
    gain=st.floats(0.1, 3.0),
    max_speed=st.floats(0.1, 2.0),
    min_turning_radius=st.sampled_from([0.0, 0.0]) | st.floats(0.1, 2.0),
    turn_in_place=st.floats(0.1, 3.0),
    heading_gain=st.floats(0.1, 4.0),
    stop_radius=st.floats(0.0, 0.5),
)
robot = st.tuples(
    st.tuples(coordinate, coordinate, heading),
    st.tuples(near, near) | st.tuples(coordinate, coordinate),
    st.tuples(speed, speed),
    config,
)


@settings(max_examples=300, deadline=None)
@given(st.lists(robot, min_size=1, max_size=40))
def test_the_kernel_gives_the_numpy_commands_to_the_bit(robots):
    pose = np.array([p for p, _, _, _ in robots], dtype=np.float64)
    slot = pose[:, :2] + np.array([s for _, s, _, _ in robots])
    slot_velocity = np.array([w for _, _, w, _ in robots], dtype=np.float64)
    gains = PursuitGains.stack([c for _, _, _, c in robots])
    assert gains.table.shape == (len(robots), COLUMNS)
    v, omega = pursuit_commands(pose, slot, slot_velocity, gains)
    expected_v, expected_omega = reference_commands(pose, slot, slot_velocity, gains.table)
    assert same_bits(v, expected_v) and same_bits(omega, expected_omega)


def test_every_branch_is_taken_and_one_robot_is_a_row_of_many():
    """Parked, spinning, a car behind at full lock, backing into a stopped slot, plain pursuit: each
    as one row of a call and alone, through :func:`pursuit_command`."""
    diff, car = PursuitConfig(), PursuitConfig(max_speed=1.5, min_turning_radius=0.44)
    cases = [  # pose, slot, slot velocity, config
        ((0.0, 0.0, 0.0), (0.01, 0.0), (0.0, 0.0), diff),  # parked
        ((0.0, 0.0, 0.0), (-1.0, 3.0), (0.0, 0.5), diff),  # spins round to a slot behind it
        ((0.0, 0.0, 0.0), (-3.0, 0.0), (0.5, 0.0), car),  # loops round at full lock
        ((0.3, 0.05, 0.0), (0.0, 0.0), (0.0, 0.0), car),  # backs into a slot that stopped
        ((0.0, 0.0, 0.3), (2.0, 1.0), (0.4, 0.1), diff),  # plain pursuit
    ]
    pose, slot, velocity = (np.array([case[k] for case in cases], dtype=np.float64) for k in range(3))
    table = PursuitGains.stack([case[3] for case in cases]).table
    v, omega = pursuit_commands(pose, slot, velocity, PursuitGains(table))
    expected = reference_commands(pose, slot, velocity, table)
    assert same_bits(v, expected[0]) and same_bits(omega, expected[1])
    assert v[0] == omega[0] == 0.0 and v[1] == 0.0 != omega[1] and v[3] < 0.0 < v[4]
    assert math.isclose(abs(omega[2] / v[2]), 1 / 0.44)
    for k, (p, s, w, c) in enumerate(cases):
        assert pursuit_command(np.array(p), np.array(s), np.array(w), c) == (v[k], omega[k])
