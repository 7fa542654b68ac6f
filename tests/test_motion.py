"""Leader motion sources, driven by ideal unicycle kinematics integrated here."""

import math
import types

import numpy as np
import pytest

from swarm.sim.motion import (
    MotionSource,
    RandomWalker,
    RouteFollower,
    Scripted,
    make_motion,
    pattern_route,
)

DT = 0.01


def unicycle(source, pose, seconds, dt=DT):
    """Integrate x += v cos θ dt, y += v sin θ dt, θ += ω dt; stop once the source is done."""
    pose = np.array(pose, dtype=float)
    poses, commands = [pose.copy()], []
    for step in range(round(seconds / dt)):
        v, w = source.command(step * dt, pose)
        commands.append((v, w))
        pose = pose + dt * np.array([v * math.cos(pose[2]), v * math.sin(pose[2]), w])
        poses.append(pose)
        if source.done:
            break
    return np.array(poses), np.array(commands)


def distance_to_polyline(points, polyline):
    a, d = polyline[:-1], np.diff(polyline, axis=0)
    rel = points[:, None, :] - a[None]
    u = np.clip(np.einsum("mkj,kj->mk", rel, d) / np.einsum("kj,kj->k", d, d), 0.0, 1.0)
    gap = rel - u[..., None] * d[None]
    return np.hypot(gap[..., 0], gap[..., 1]).min(axis=1)


L_ROUTE = np.array([[1.0, 1.0], [6.0, 1.0], [6.0, 6.0]])


def test_every_source_is_a_motion_source():
    rng = np.random.default_rng(0)
    for source in (RouteFollower(L_ROUTE), RandomWalker(rng), Scripted([(0, 1, 0, 0)])):
        assert isinstance(source, MotionSource)


def test_route_follower_reaches_the_end_of_an_l_and_stays_on_it():
    follower = RouteFollower(L_ROUTE)
    poses, commands = unicycle(follower, (1.0, 1.0, 0.0), 60.0)
    assert follower.done
    assert np.hypot(*(poses[-1, :2] - L_ROUTE[-1])) <= follower.tolerance
    assert distance_to_polyline(poses[:, :2], L_ROUTE).max() < 0.3
    v = commands[:, 0]
    assert v[0] == 0.0 and v.max() == pytest.approx(0.5)  # from rest, up to cruise
    assert np.all(np.diff(v) <= 0.5 * DT + 1e-12)  # speeds up no faster than accel
    assert v[-1] < 0.1  # and slows to a stop
    assert follower.command(100.0, poses[-1]) == (0.0, 0.0)


def test_route_follower_with_an_ackermann_curvature_limit():
    follower = RouteFollower(L_ROUTE, lookahead=1.5, max_curvature=1.0)
    poses, commands = unicycle(follower, (1.0, 1.0, 0.0), 60.0)
    assert follower.done
    moving = commands[:, 0] > 0
    assert np.all(np.abs(commands[moving, 1]) <= commands[moving, 0] * 1.0 + 1e-12)
    assert distance_to_polyline(poses[:, :2], L_ROUTE).max() < 0.6


def test_route_follower_follows_a_route_that_crosses_itself_in_order():
    route = pattern_route("pinwheel", 10.0, (10.0, 10.0), 0.0)
    follower = RouteFollower(route, speed=1.0)
    poses, _ = unicycle(follower, (10.0, 10.0, 0.0), 200.0)
    assert follower.done and follower.progress == pytest.approx(follower.length, abs=0.2)
    assert distance_to_polyline(poses[:, :2], route).max() < 0.3


@pytest.mark.parametrize("name", ["pinwheel", "spiral", "open", "love"])
def test_pattern_route_has_the_requested_size_start_and_heading(name):
    size, origin, heading = 12.0, np.array([3.0, -2.0]), 2.0
    route = pattern_route(name, size, origin, heading)
    d = route[:, None] - route[None]
    assert np.hypot(d[..., 0], d[..., 1]).max() == pytest.approx(size)
    assert np.allclose(route[0], origin)
    first = route[1] - route[0]
    assert math.atan2(first[1], first[0]) == pytest.approx(heading, abs=0.05)
    # fits a size × size box whatever the heading
    assert np.all(np.ptp(pattern_route(name, size, origin, 0.7), axis=0) <= size + 1e-9)


def test_pattern_route_rejects_unknown_patterns():
    with pytest.raises(ValueError, match="unknown pattern 'circle'"):
        pattern_route("circle", 5.0, (0, 0), 0.0)


def walk(seed, arena=(30.0, 30.0), seconds=120.0, dt=DT):
    walker = RandomWalker(np.random.default_rng(seed), arena=arena)
    return unicycle(walker, (arena[0] / 2, arena[1] / 2, 0.0), seconds, dt)


def test_random_walker_is_deterministic_per_seed():
    a, b, c = walk(1, seconds=30.0), walk(1, seconds=30.0), walk(2, seconds=30.0)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.allclose(a[0][-1], c[0][-1])


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("arena", [(30.0, 30.0), (12.0, 10.0)])
def test_random_walker_stays_in_the_arena_at_walking_speed(seed, arena):
    poses, commands = walk(seed, arena)
    assert len(commands) == 12000
    body = 0.25  # half a person's width: the walker never brushes a wall
    assert np.all(poses[:, :2] > body) and np.all(poses[:, :2] < np.subtract(arena, body))
    v, w = commands.T
    assert v[0] == 0.0 and np.all(v >= 0.0)
    assert 1.0 < v[500:].mean() < 1.4  # people walk at about 1.2 m/s
    assert np.all(np.abs(np.diff(w)) <= RandomWalker.TURN_ACCEL * DT + 1e-12)  # the heading wanders smoothly
    assert np.std(np.diff(poses[:, 2])) > 0  # ... but it does wander


def test_random_walker_draws_depend_on_time_not_on_the_call_rate():
    # in open space (no wall steering) the commands at shared times agree for any step
    fine = RandomWalker(np.random.default_rng(5), arena=(1000.0, 1000.0), accel=100.0)
    coarse = RandomWalker(np.random.default_rng(5), arena=(1000.0, 1000.0), accel=100.0)
    centre = np.array([500.0, 500.0, 0.0])
    a = [fine.command(k * 0.01, centre) for k in range(1001)]
    b = [coarse.command(k * 0.05, centre) for k in range(201)]
    assert np.allclose(a[::5][1:], b[1:])


def test_random_walker_ends_after_its_duration():
    walker = RandomWalker(np.random.default_rng(0), duration=2.0)
    _, commands = unicycle(walker, (10.0, 10.0, 0.0), 10.0)
    assert walker.done and len(commands) == 201 and commands[-1].tolist() == [0.0, 0.0]


def test_scripted_gives_each_segment_in_its_interval():
    script = Scripted([(0.0, 1.0, 0.5, 0.0), (1.5, 2.5, 0.2, -0.4)])
    pose = np.zeros(3)
    expected = {0.0: (0.5, 0.0), 0.99: (0.5, 0.0), 1.0: (0.0, 0.0), 1.2: (0.0, 0.0)}
    expected |= {1.5: (0.2, -0.4), 2.49: (0.2, -0.4)}
    for t, twist in expected.items():
        assert script.command(t, pose) == twist
        assert not script.done
    assert script.command(2.5, pose) == (0.0, 0.0) and script.done


@pytest.mark.parametrize(
    "segments", [[], [(0, 1, 0.5)], [(1, 0, 0.5, 0)], [(0, 2, 0, 0), (1, 3, 0, 0)], [(0, math.inf, 1, 0)]]
)
def test_scripted_rejects_bad_segments(segments):
    with pytest.raises(ValueError, match="segment"):
        Scripted(segments)


def test_make_motion_builds_every_kind():
    rng, arena = np.random.default_rng(0), (20.0, 20.0)
    route = make_motion("route", {"waypoints": L_ROUTE.tolist(), "speed": 0.3}, rng, arena)
    assert isinstance(route, RouteFollower) and route.speed == 0.3
    pattern = make_motion(
        "pattern", {"name": "spiral", "size": 8, "origin": [10, 10], "lookahead": 1}, rng, arena
    )
    assert isinstance(pattern, RouteFollower) and np.allclose(pattern.waypoints[0], [10, 10])
    walker = make_motion("random_walk", {"speed": 1.0}, rng, arena)
    assert isinstance(walker, RandomWalker) and walker.arena == arena
    world_arena = types.SimpleNamespace(width=20.0, height=20.0)  # what swarm.sim.world.Arena offers
    assert make_motion("random_walk", {}, rng, world_arena).arena == arena
    script = make_motion("scripted", {"segments": [[0, 1, 0.5, 0.1]]}, rng, arena)
    assert script.command(0.5, np.zeros(3)) == (0.5, 0.1)


@pytest.mark.parametrize(
    ("kind", "params", "message"),
    [
        ("teleport", {}, "unknown motion kind 'teleport'"),
        ("route", {"waypoints": [[0, 0], [1, 1]], "sped": 1.0}, "unknown parameter 'sped'"),
        ("pattern", {"name": "spiral", "size": 5}, "missing parameter 'origin'"),
        ("random_walk", {"speed": -1.0}, "speed must be positive"),
        ("random_walk", {"turn_sigma": "fast"}, "turn_sigma must be a number"),
        ("scripted", {"segments": [[0, 1, 0, 0]], "loop": True}, "unknown parameter 'loop'"),
        ("route", {"waypoints": [[1, 1], [25, 1]]}, "leaves the arena"),
    ],
)
def test_make_motion_is_strict(kind, params, message):
    with pytest.raises(ValueError, match=message):
        make_motion(kind, params, np.random.default_rng(0), (20.0, 20.0))


def drive(route, pose, slot, seconds, dt=0.01, t0=0.0, driver=0):
    """Integrate a unicycle driven by ``route`` from ``pose`` in ``slot`` from ``t0`` (robot ``driver``
    leading); the final pose."""
    x, y, th = pose
    for k in range(round(seconds / dt)):
        v, w = route.command(t0 + k * dt, np.array([x, y, th]), slot, driver)
        x, y, th = x + v * math.cos(th) * dt, y + v * math.sin(th) * dt, th + w * dt
    return x, y, th


def test_a_leader_in_a_slot_drives_the_routes_offset_curve():
    """A route is the formation's: a leader one metre to the left of the reference point drives one
    metre to the left of the route."""
    route = RouteFollower([(0.0, 0.0), (50.0, 0.0)], speed=0.5, lookahead=1.0)
    x, y, th = drive(route, (0.0, 1.0, 0.0), (0.0, 1.0), 20.0)
    assert y == pytest.approx(1.0, abs=0.02) and x > 8.0 and abs(th) < 0.02
    assert route.progress == pytest.approx(x, abs=0.05)  # progress is the reference point's


def test_a_new_leader_drives_on_from_where_the_swarm_is_not_back_to_the_route():
    """The swarm drifted 2 m off the route; at the handover the rest of the route moves with it."""
    route = RouteFollower([(0.0, 0.0), (50.0, 0.0)], speed=0.5, lookahead=1.0)
    drive(route, (0.0, 0.0, 0.0), (0.0, 0.0), 4.0)
    start = route.progress
    # A new leader (robot 1), its slot 1 m left: 2 m of drift.
    x, y, _ = drive(route, (start, 3.0, 0.0), (0.0, 1.0), 10.0, t0=4.0, driver=1)
    assert y == pytest.approx(3.0, abs=0.02)  # straight on, parallel to the route
    assert x > start + 4.0


def test_a_slot_that_moves_under_the_same_leader_moves_the_leader_not_the_route():
    """A front handover re-forms the formation: the leader's slot moves from 1 m left of the reference
    point to the point itself, and the leader drives onto the route."""
    route = RouteFollower([(0.0, 0.0), (50.0, 0.0)], speed=0.5, lookahead=1.0)
    drive(route, (0.0, 1.0, 0.0), (0.0, 1.0), 4.0)
    x, y, _ = drive(route, (route.progress, 1.0, 0.0), (0.0, 0.0), 12.0, t0=4.0)  # driver 0 throughout
    assert y == pytest.approx(0.0, abs=0.05) and x > 7.0
