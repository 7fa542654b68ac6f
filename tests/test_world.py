"""The pymunk world: robots follow their wheels, walls and obstacles stop them, physics pushes."""

import math

import numpy as np
import pymunk
import pytest

from swarm.sim.kinematics import AckermannLimits, DiffDriveLimits, Fleet, unicycle_step
from swarm.sim.world import (
    COLLISION_SLOP,
    Arena,
    CircleObstacle,
    PolygonObstacle,
    RobotBody,
    World,
)

R = RobotBody().radius
H = 0.01 / 2  # one physics substep with the default dt and substeps


def make(poses, arena=(6.0, 4.0), obstacles=(), bodies=None, limits=None, **kwargs):
    n = len(poses)
    return World(
        arena,
        obstacles,
        bodies or [RobotBody()] * n,
        poses,
        Fleet(limits or [DiffDriveLimits()] * n),
        **kwargs,
    )


def drive(world, v, omega, steps):
    for _ in range(steps):
        world.step(v, omega)


def test_driving_straight_at_half_a_metre_per_second_for_two_seconds_covers_about_a_metre():
    world = make([[1.0, 2.0, 0.0]])
    drive(world, [0.5], [0.0], 200)
    # The fleet ramps up in 25 steps of 0.02 m/s and holds each speed for a step: 0.94 m.
    # The body follows one substep (5 ms) late: 2.5 mm less. That is 1 m - v²/2a exactly.
    assert world.pose[0, 0] - 1.0 == pytest.approx(0.94 - 0.5 * H, abs=1e-9)
    assert world.pose[0, 0] - 1.0 == pytest.approx(1.0 - 0.5**2 / (2 * 2.0), abs=1e-9)
    assert world.pose[0, 1:].tolist() == pytest.approx([2.0, 0.0], abs=1e-12)
    assert world.velocity[0].tolist() == pytest.approx([0.5, 0.0, 0.0], abs=1e-12)
    assert world.t == pytest.approx(2.0)
    assert world.collision_counts == {"robot": 0, "wall": 0, "obstacle": 0}


def test_in_free_space_a_robot_follows_its_kinematics_one_substep_behind():
    limits = [DiffDriveLimits(), AckermannLimits()]
    world = make([[2.0, 2.0, 0.0], [4.0, 2.0, 1.0]], limits=limits)
    fleet, pose = Fleet(limits), world.pose.copy()
    for step in range(400):
        cmd_v, cmd_omega = [0.4, 0.8], [1.5 * math.sin(step / 40), -1.0]
        world.step(cmd_v, cmd_omega)
        v, omega = fleet.step(cmd_v, cmd_omega, world.dt)
        pose = unicycle_step(pose, v, omega, world.dt)
        behind = unicycle_step(pose, v, omega, -H)
        assert np.abs(world.pose[:, :2] - behind[:, :2]).max() < 1e-4  # 0.1 mm over 4 m of arcs
        assert np.abs(world.pose[:, 2] - behind[:, 2]).max() < 1e-9
    assert np.array_equal(world.drive_twist, np.stack([v, omega], axis=1))


def test_a_robot_driving_into_a_wall_stops_at_it_while_its_wheels_turn():
    world = make([[4.0, 2.0, 0.0]])
    drive(world, [1.0], [0.0], 400)
    assert world.pose[0, 0] == pytest.approx(6.0 - R, abs=1.5 * COLLISION_SLOP)
    assert np.abs(world.velocity[0]).max() < 1e-9
    assert world.drive_twist[0].tolist() == [1.0, 0.0]  # wheels at full speed: slipping
    assert world.collision_counts["wall"] == 1
    assert world.robot_collision_counts["wall"].tolist() == [1]
    [(t, a, b, kind)] = world.drain_collisions()
    assert (a, b, kind) == (0, None, "wall")
    assert t == pytest.approx(2.055, abs=0.006)  # 0.25 m in 0.5 s accelerating, 1.55 m at 1 m/s
    assert world.drain_collisions() == []


def test_two_robots_driving_at_each_other_collide_and_do_not_pass():
    world = make([[1.0, 2.0, 0.0], [3.0, 2.0, math.pi]])
    for _ in range(300):
        world.step([0.8, 0.8], [0.0, 0.0])
        gap = world.pose[1, 0] - world.pose[0, 0]
        assert gap >= 2 * R - 2 * COLLISION_SLOP
    assert world.pose[:, 0] == pytest.approx([2.0 - R, 2.0 + R], abs=2 * COLLISION_SLOP)
    assert world.collision_counts["robot"] == 1
    assert world.robot_collision_counts["robot"].tolist() == [1, 1]
    [(_, a, b, kind)] = world.drain_collisions()
    assert (a, b, kind) == (0, 1, "robot")


def test_a_pushed_robot_moves():
    world = make([[1.0, 2.0, 0.0], [2.0, 2.0, 0.0]], bodies=[RobotBody(mass=20.0), RobotBody(mass=2.0)])
    drive(world, [0.5, 0.0], [0.0, 0.0], 300)
    assert world.pose[1, 0] > 2.5  # its wheels never turned...
    assert world.drive_twist[1].tolist() == [0.0, 0.0]
    assert world.velocity[1, 0] == pytest.approx(0.5, abs=0.01)  # ...the heavier robot pushes it
    assert world.pose[1, 0] - world.pose[0, 0] == pytest.approx(2 * R, abs=2 * COLLISION_SLOP)


def test_same_commands_give_identical_worlds():
    rng = np.random.default_rng(7)
    poses = np.c_[np.arange(6) * 0.6 + 0.7, np.full(6, 0.6), rng.uniform(-3, 3, 6)]
    cmds = np.repeat(rng.uniform(-2.0, 2.0, (20, 2, 6)), 15, axis=0)  # each held for 0.15 s
    runs = []
    for _ in range(2):
        world = make(poses, arena=(4.5, 1.2), limits=[DiffDriveLimits(), AckermannLimits()] * 3)
        for cmd_v, cmd_omega in cmds:
            world.step(cmd_v, cmd_omega)
        runs.append((world.pose.copy(), world.velocity.copy(), world.drain_collisions()))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    assert runs[0][2] == runs[1][2] and len(runs[0][2]) > 5


@pytest.mark.parametrize(
    "obstacle",
    [
        PolygonObstacle(((3.0, 1.0), (4.0, 1.0), (4.0, 3.0), (3.0, 3.0))),  # face at x = 3
        CircleObstacle(3.5, 2.0, 0.5),
    ],
)
def test_an_obstacle_blocks(obstacle):
    world = make([[1.0, 2.0, 0.0]], obstacles=[obstacle])
    drive(world, [1.0], [0.0], 400)
    assert world.pose[0, 0] == pytest.approx(3.0 - R, abs=1.5 * COLLISION_SLOP)
    assert world.collision_counts == {"robot": 0, "wall": 0, "obstacle": 1}
    assert [e[1:] for e in world.drain_collisions()] == [(0, None, "obstacle")]


def test_the_bulk_state_matches_each_body():
    world = make([[1.0, 1.0, 0.0], [3.0, 1.2, 2.0], [1.6, 1.0, -1.0]])
    drive(world, [0.7, 0.3, -0.5], [0.5, -2.0, 1.0], 150)
    for i, body in enumerate(world.robot_bodies):
        assert world.pose[i].tolist() == [body.position.x, body.position.y, body.angle]
        assert world.velocity[i].tolist() == [body.velocity.x, body.velocity.y, body.angular_velocity]


def test_adding_a_body_behind_the_worlds_back_is_caught():
    world = make([[1.0, 1.0, 0.0]])
    world.space.add(pymunk.Body(1.0, 1.0))
    with pytest.raises(RuntimeError, match="added to or removed"):
        world.step([0.0], [0.0])


def test_specs_are_validated():
    with pytest.raises(ValueError, match="convex"):
        PolygonObstacle(((0, 0), (2, 0), (1, 0.5), (2, 2), (0, 2)))
    with pytest.raises(ValueError, match="at least 3"):
        PolygonObstacle(((0, 0), (1, 0)))
    with pytest.raises(ValueError, match="radius"):
        CircleObstacle(1.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="positive"):
        RobotBody(mass=0.0)
    with pytest.raises(ValueError, match="positive"):
        Arena(0.0, 1.0)
    assert PolygonObstacle([[0, 0], [1, 0], [0, 1]]).vertices == ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"poses": [[1.0, 1.0, 0.0], [1.3, 1.0, 0.0]]}, "robot 0 starts overlapping robot 1"),
        ({"poses": [[0.1, 1.0, 0.0]]}, "not inside"),
        ({"poses": [[2.0, 2.0, 0.0]], "obstacles": [CircleObstacle(2.0, 2.3, 0.2)]}, "an obstacle"),
        ({"poses": [[1.0, 1.0]]}, "shape"),
        ({"poses": [[1.0, 1.0, 0.0]], "limits": [DiffDriveLimits()] * 2}, "fleet has 2"),
        ({"poses": [[1.0, 1.0, 0.0]], "substeps": 0}, "substeps"),
        ({"poses": [[1.0, 1.0, 0.0]], "friction": 0.0}, "friction"),
        ({"poses": [[1.0, 1.0, 0.0]], "dt": -0.1}, "dt"),
    ],
)
def test_bad_worlds_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make(kwargs.pop("poses"), **kwargs)


def test_the_control_bodies_get_the_numpy_reference_velocities_bit_for_bit():
    """The compiled control-velocity kernel against the relation in numpy (World.step's docstring)."""
    limits = [DiffDriveLimits(), AckermannLimits(), DiffDriveLimits()]
    world = make([[1.0, 1.0, 0.0], [3.0, 2.0, 1.0], [5.0, 3.0, -2.0]], limits=limits, substeps=3)
    controls = [
        next(c.a for c in body.constraints if isinstance(c, pymunk.PivotJoint)) for body in world.robot_bodies
    ]
    for step in range(300):
        pose, velocity = world.pose.copy(), world.velocity.copy()  # what the step starts from
        world.step([0.6, 0.8, 0.0 if step < 100 else -0.3], [1.2 * math.sin(step / 30), -0.7, 0.5])
        v, omega = world.drive_twist.T
        half = omega * (0.5 * world.dt)
        heading = pose[:, 2] + velocity[:, 2] * (world.dt / world.substeps) + half
        speed = v * np.divide(np.sin(half), half, out=np.ones(3), where=half != 0.0)
        for i, control in enumerate(controls):
            want = (speed[i] * np.cos(heading[i]), speed[i] * np.sin(heading[i]), omega[i])
            assert (*control.velocity, control.angular_velocity) == want


def test_a_step_refuses_a_space_changed_while_it_ran():
    """A substep is the C call of Space.step alone (World's _BulkIO.step): what Space.step would have
    run after it, deferred work or a post-step callback, is refused, not silently skipped."""
    world = make([[1.0, 1.0, 0.0]])
    world.step([0.5], [0.0])  # a step of the world as built is fine
    world.space.add_post_step_callback(lambda space: None, "later")
    with pytest.raises(RuntimeError, match="changed during a step"):
        world.step([0.5], [0.0])


def test_the_drive_twist_is_the_fleets_table_and_a_new_one_every_step():
    world = make([[1.0, 1.0, 0.0], [3.0, 2.0, 0.0]])
    world.step([0.5, 0.2], [0.0, 1.0])
    first = world.drive_twist
    world.step([0.5, 0.2], [0.0, 1.0])
    assert world.drive_twist is not first  # kept by a caller, it does not change under it
    assert first.shape == world.drive_twist.shape == (2, 2)
    fleet = Fleet([DiffDriveLimits(), AckermannLimits()])
    twin = Fleet([DiffDriveLimits(), AckermannLimits()])
    for _ in range(20):
        v, omega = fleet.step([0.5, 0.4], [1.0, 0.5], 0.01)
        table = twin.drive([0.5, 0.4], [1.0, 0.5], 0.01)
        assert np.array_equal(np.stack([v, omega], axis=1), table)
