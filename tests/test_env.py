"""The PettingZoo environment: every PettingZoo check on every shipped scenario, and what they leave out."""

import functools
import os
import pickle
import re
import warnings

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    performance_benchmark,
    render_test,
    seed_test,
    state_test,  # its functions are named test_*: not imported by name
)

from swarm import env as swarm_env
from swarm.env import heuristic_policy, parallel_env
from swarm.env.options import BASE_SET, PHYSICS
from swarm.env.spaces import observation_fields
from swarm.log.runlog import read_log
from swarm.run.runner import Run, execute
from swarm.scenario.spec import load, shipped

QUICK = {"leader.warmup": 0.3, "estimator.calibrate_s": 0.2}
"""A short warm-up at rest: the checks reset often, and the API does not depend on its length."""

FIELD = {name: k for k, name in enumerate(observation_fields(8, 4))}


def quick(name, **options):
    """A short-episode env of scenario ``name`` (a parallel one, or the AEC one with ``aec=True``)."""
    aec = options.pop("aec", False)
    options = {"max_cycles": 12, "set": QUICK, **options}
    return (swarm_env.env if aec else parallel_env)(name, **options)


@pytest.mark.parametrize("name", sorted(shipped()))
def test_every_pettingzoo_check_passes_on_every_shipped_scenario(name, monkeypatch):
    from matplotlib.backend_bases import FigureCanvasBase

    # Headless (Agg), the human window is never shown: pyplot.pause's event loop only sleeps (10 ms a
    # frame), and draw_idle rasterizes a figure nobody sees, on every step and reset of render_test's
    # human pass (some 20 frames a scenario, 0.3 s). Both are skipped here; the human path of the
    # env's renderer (its pyplot figure, every artist updated each frame, None returned) still runs,
    # and the same artists are rasterized by the rgb_array pass of render_test just after, as a human
    # frame is in test_rgb_array_frames_and_a_headless_human_window.
    monkeypatch.setattr(FigureCanvasBase, "start_event_loop", lambda self, timeout=0: None)
    monkeypatch.setattr(FigureCanvasBase, "draw_idle", lambda self, *args, **kwargs: None)
    # 0.1 s at rest, the shortest calibration (one IMU sample at 10 Hz): some 20 resets a scenario
    make = functools.partial(quick, name, set={"leader.warmup": 0.1, "estimator.calibrate_s": 0.1})
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a check's warning is a failure here
        parallel_api_test(make(), num_cycles=15)
        parallel_seed_test(make, num_cycles=15)
        api_test(make(aec=True), num_cycles=15)
        seed_test(functools.partial(make, aec=True), num_cycles=15)
        render_test(functools.partial(make, aec=True, max_cycles=4))
        state_test(make(aec=True), make(), num_cycles=15)


def test_the_state_is_the_whole_swarm_in_the_arena_frame():
    env = quick("wedge")
    with pytest.raises(RuntimeError, match="reset"):
        env.state()
    env.reset(seed=1)
    state = env.state().reshape(env.n, 12)
    pose = env.run.world.pose
    w, h = env.scenario.world.arena
    assert state[:, 0] == pytest.approx(2 * pose[:, 0] / w - 1, abs=1e-6)
    assert state[:, 1] == pytest.approx(2 * pose[:, 1] / h - 1, abs=1e-6)
    assert state[:, 9].tolist() == [1.0] + [0.0] * (env.n - 1)  # robot 0 leads wedge
    assert env.state_space.contains(env.state())
    env.close()


def rollout(env, seed, steps):
    """Observations, rewards and infos of ``steps`` steps of sampled actions after ``reset(seed=seed)``."""
    obs, infos = env.reset(seed=seed)
    trace = [(obs, infos)]
    for _ in range(steps):
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rewards, _, _, infos = env.step(actions)
        trace.append((obs, rewards, infos))
        if not env.agents:
            break
    return trace


def same(a, b):
    """Exactly equal nested dicts, lists and arrays."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b)
    return a == b


def test_two_envs_with_one_seed_give_identical_rollouts_and_another_seed_does_not():
    first = rollout(quick("wedge", max_cycles=60), 7, 60)
    again = rollout(quick("wedge", max_cycles=60), 7, 60)
    other = rollout(quick("wedge", max_cycles=60), 8, 60)
    assert same(first, again)
    assert not same(first, other)  # IMU noise and sampled actions both differ


def test_unseeded_resets_draw_their_seeds_from_the_env_alone():
    a, b = quick("pattern_open"), quick("pattern_open")
    a.reset(seed=5)
    b.reset(seed=5)
    assert same(a.reset(), b.reset())  # the next episode's seed comes from one generator per env
    c, d = quick("pattern_open"), quick("pattern_open")
    assert same(c.reset(), d.reset(seed=c.scenario.seed))  # never seeded: the scenario's own seed


def test_the_env_pickles_as_its_configuration_fresh_and_mid_episode():
    env = quick("relay", robots=4, ticks=2)
    copy = pickle.loads(pickle.dumps(env))
    assert copy.possible_agents == env.possible_agents and copy.run is None
    env.reset(seed=3)
    env.step({a: env.action_space(a).sample() for a in env.agents})
    later = pickle.loads(pickle.dumps(env))  # a live run (sessions, a pymunk space) is not copied
    assert later.run is None and later.options == env.options
    assert same(later.reset(seed=3), env.reset(seed=3)) and same(copy.reset(seed=3), env.reset(seed=3))


def test_unknown_or_bad_options_are_errors_that_name_them():
    with pytest.raises(TypeError, match="'speed'"):
        parallel_env("wedge", speed=2)
    with pytest.raises(TypeError, match="'colision'"):
        parallel_env("wedge", weights={"colision": 2.0})
    with pytest.raises(ValueError, match="ticks"):
        parallel_env("wedge", ticks=0)
    with pytest.raises(ValueError, match="controlled"):
        parallel_env("wedge", controlled="some")
    with pytest.raises(ValueError, match="physics must be one of scenario, fast, got 'quick'"):
        parallel_env("wedge", physics="quick")
    with pytest.raises(ValueError, match=r"weights\.effort"):
        parallel_env("wedge", weights={"effort": -1.0})
    with pytest.raises(ValueError, match=r"imu\.presett"):  # a scenario key is checked like the file's
        parallel_env("wedge", set={"imu.presett": "noiseless"})
    with pytest.raises(TypeError, match="set must be"):
        parallel_env("wedge", set="imu.preset=noiseless")
    with pytest.raises(ValueError, match="no robot can be controlled"):
        parallel_env("wedge", robots=1)


def test_bad_actions_and_steps_out_of_turn_are_errors():
    env = quick("pattern_open", max_cycles=2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="'robot_0'"):  # the leader is not an agent here
        env.step({"robot_0": np.zeros(2)})
    with pytest.raises(ValueError, match="'robot_2'"):
        env.step({"robot_1": np.zeros(2), "robot_2": np.zeros(3)})
    with pytest.raises(ValueError, match="'robot_1'"):
        env.step({"robot_1": np.array([np.nan, 0.0])})
    env.step({})
    env.step({})
    assert env.agents == []
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step({})


def test_agents_and_spaces_follow_the_roles_and_the_scenario():
    assert parallel_env("wedge").possible_agents == [f"robot_{i}" for i in range(1, 6)]
    assert parallel_env("wedge", controlled="leader").possible_agents == ["robot_0"]
    assert len(parallel_env("wedge", controlled="all").possible_agents) == 6
    assert len(parallel_env("handover_schedule").possible_agents) == 5  # anyone may follow
    env = parallel_env("wedge", robots=12, window=3, neighbours=2)
    assert len(env.possible_agents) == 11
    space = env.observation_space("robot_4")
    assert space is env.observation_space("robot_4") and space == env.observation_space("robot_9")
    assert space.shape == (len(observation_fields(3, 2)),) == (13 + 2 * 3 + 3 * 2,)
    assert space.dtype == np.float32 and space.low.min() == -1.0 and space.high.max() == 1.0
    action = env.action_space("robot_4")
    assert action is env.action_space("robot_4") and action.shape == (2,)


def test_an_observation_is_in_the_robots_own_frame_and_normalised():
    from swarm.env.actions import ActionScale
    from swarm.env.spaces import Observer, Situation
    from swarm.sim.kinematics import AckermannLimits, DiffDriveLimits, Fleet

    scale = ActionScale.of(Fleet([DiffDriveLimits(), AckermannLimits(max_speed=1.5)]))
    observer = Observer(scale, distance=2.0, window=2, neighbours=2)
    pose = np.array([[0.0, 0.0, np.pi / 2], [1.0, 0.0, 0.0]])  # robot 0 faces +y
    velocity = np.array([[0.0, 0.5, 1.0], [0.75, 0.0, 0.0]])
    s = Situation(
        pose=pose,
        velocity=velocity,
        is_leader=np.array([True, False]),
        is_controlled=np.array([False, True]),
        is_alive=np.array([True, True]),
        slot=np.array([[0.0, 0.0], [1.0, 1.0]]),
        slot_velocity=np.array([[0.0, 0.0], [0.0, 1.5]]),
        path=np.array([[[0.0, 0.0], [0.0, 0.0]], [[1.0, -9.0], [1.0, 1.0]]]),
        odometry_pose=pose,  # perfect odometry: the same arrays
        odometry_velocity=velocity,
    )
    obs = observer(s)
    fields = {name: k for k, name in enumerate(observation_fields(2, 2))}
    first = {name: float(obs[0, k]) for name, k in fields.items()}
    second = {name: float(obs[1, k]) for name, k in fields.items()}
    assert first["v_forward"] == pytest.approx(0.5) and first["v_left"] == pytest.approx(0.0, abs=1e-12)
    assert first["yaw_rate"] == pytest.approx(1.0 / (2 * 1.0 / 0.3))
    assert (first["cos_heading"], first["sin_heading"]) == pytest.approx((0.0, 1.0), abs=1e-12)
    assert first["neighbour_0_x"] == pytest.approx(0.0, abs=1e-12)  # robot 1 is to its right
    assert first["neighbour_0_y"] == pytest.approx(-0.5)
    assert (first["neighbour_0_present"], first["neighbour_1_present"]) == (1.0, 0.0)
    assert (first["is_leader"], first["is_controlled"], first["is_ackermann"]) == (1.0, 0.0, 0.0)
    assert second["v_forward"] == pytest.approx(0.5)  # 0.75 of the car's 1.5 m/s
    assert (second["slot_x"], second["slot_y"]) == pytest.approx((0.0, 0.5))  # 1 m to its left, over 2 m
    assert (second["slot_vx"], second["slot_vy"]) == pytest.approx((0.0, 1.0))
    assert second["path_0_y"] == -1.0  # 9 m away: clipped to the box
    assert (second["is_controlled"], second["is_ackermann"]) == (1.0, 1.0)
    assert obs.dtype == np.float32 and obs.shape == (2, observer.size)


def test_a_robot_observes_itself_through_its_odometry_and_its_neighbours_as_they_are():
    """Odometry that has drifted (1 m east, turned a quarter left): the robot's own motion and its
    slot are seen from where its odometry puts it; its neighbour from where it truly stands."""
    from swarm.env.actions import ActionScale
    from swarm.env.spaces import Observer, Situation
    from swarm.sim.kinematics import DiffDriveLimits, Fleet

    scale = ActionScale.of(Fleet([DiffDriveLimits(), DiffDriveLimits()]))
    observer = Observer(scale, distance=2.0, window=1, neighbours=1)
    pose = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # robot 1 truly 1 m to robot 0's left
    believed = np.array([[1.0, 0.0, np.pi / 2], [0.0, 1.0, 0.0]])
    s = Situation(
        pose=pose,
        velocity=np.zeros((2, 3)),
        is_leader=np.array([False, True]),
        is_controlled=np.array([True, False]),
        is_alive=np.array([True, True]),
        slot=np.array([[1.0, 1.0], [0.0, 1.0]]),  # 1 m ahead of where its odometry says it faces
        slot_velocity=np.zeros((2, 2)),
        path=np.array([[[1.0, 1.0]], [[0.0, 1.0]]]),
        odometry_pose=believed,
        odometry_velocity=np.array([[0.0, 0.5, 0.2], [0.0, 0.0, 0.0]]),  # moving along its believed heading
    )
    fields = {name: k for k, name in enumerate(observation_fields(1, 1))}
    first = {name: float(observer(s)[0, k]) for name, k in fields.items()}
    assert (first["slot_x"], first["slot_y"]) == pytest.approx((0.5, 0.0), abs=1e-12)  # ahead, in odometry
    assert (first["v_forward"], first["v_left"]) == pytest.approx((0.5, 0.0), abs=1e-12)
    assert (first["cos_heading"], first["sin_heading"]) == pytest.approx((0.0, 1.0), abs=1e-12)
    assert first["yaw_rate"] == pytest.approx(0.2 / (2 * 1.0 / 0.3))
    # the neighbour: truly 1 m to its left in its true frame (not 1 m ahead, as the odometry would say)
    assert (first["neighbour_0_x"], first["neighbour_0_y"]) == pytest.approx((0.0, 0.5), abs=1e-12)


def test_with_modelled_odometry_observations_follow_it_and_the_state_keeps_the_truth():
    env = parallel_env("wedge", set=["odometry.preset=typical"], max_cycles=60, ticks=10)
    env.reset(seed=3)
    for _ in range(60):
        obs, *_ = env.step({a: np.zeros(2, dtype=np.float32) for a in env.agents})
    fields = observation_fields(env.options.window, env.options.neighbours)
    cos, sin = fields.index("cos_heading"), fields.index("sin_heading")
    believed, true = env.run.own_poses()[:, 2], env.run.world.pose[:, 2]
    assert np.abs(believed - true).max() > 1e-4  # it has drifted: the test can tell them apart
    for agent in env.possible_agents:
        robot = int(agent.removeprefix("robot_"))
        assert obs[agent][cos] == pytest.approx(np.cos(believed[robot]), abs=1e-6)
        assert obs[agent][sin] == pytest.approx(np.sin(believed[robot]), abs=1e-6)
    state = env.state().reshape(env.n, -1)
    assert np.allclose(state[:, 2], np.cos(true), atol=1e-6)  # the state's cos and sin of the true heading
    assert np.allclose(state[:, 3], np.sin(true), atol=1e-6)
    env.close()


def test_with_a_range_and_bearing_sensor_the_neighbours_are_its_sightings():
    """relay's followers close the loop with range-and-bearing: each robot observes the robots its
    sensor read last (nearest as measured first, a lost or hidden one absent), not the truth."""
    from swarm.env.spaces import sighted

    env = parallel_env("relay", max_cycles=30, ticks=10)
    obs, _ = env.reset(seed=2)
    for _ in range(30):
        obs, *_ = env.step({a: np.zeros(2, dtype=np.float32) for a in env.agents})
    readings = env.run.readings
    assert readings is not None and len(readings)
    k = env.options.neighbours
    fields = observation_fields(env.options.window, k)
    near = min(k, env.n - 1)
    offsets, present = sighted(readings, env.n, near)
    assert not present.all() or len(readings) == env.n * (env.n - 1)  # the test can tell them apart
    for agent in env.possible_agents:
        robot = int(agent.removeprefix("robot_"))
        for j in range(near):
            x, y = (fields.index(f"neighbour_{j}_{axis}") for axis in "xy")
            seen = offsets[robot, j] / env.options.distance
            assert obs[agent][x] == pytest.approx(np.clip(seen.real, -1, 1), abs=1e-6)
            assert obs[agent][y] == pytest.approx(np.clip(seen.imag, -1, 1), abs=1e-6)
            assert obs[agent][fields.index(f"neighbour_{j}_present")] == float(present[robot, j])
    env.close()


@pytest.mark.parametrize("order", ["C", "F"])
def test_the_observer_reads_arrays_changed_in_place_as_they_are_now(order):
    from swarm.env.actions import ActionScale
    from swarm.env.spaces import Observer, Situation
    from swarm.sim.kinematics import AckermannLimits, DiffDriveLimits, Fleet

    scale = ActionScale.of(Fleet([DiffDriveLimits(), AckermannLimits(), DiffDriveLimits()]))
    rng = np.random.default_rng(0)
    arrays = [
        np.asarray(rng.uniform(-2, 2, shape), order=order) for shape in [(3, 3), (3, 3), (3, 2), (3, 2)]
    ]
    path = rng.uniform(-2, 2, (3, 2, 2))
    flags = [np.array([True, False, False]), np.array([False, True, True]), np.ones(3, dtype=bool)]
    live = Situation(arrays[0], arrays[1], *flags, arrays[2], arrays[3], path, arrays[0], arrays[1])
    observer = Observer(scale, distance=2.0, window=2, neighbours=2)
    for _ in range(3):  # the same arrays each time, changed in place between the calls, as an env does
        fresh = Observer(scale, distance=2.0, window=2, neighbours=2)(
            live._replace(**{f: np.copy(a) for f, a in live._asdict().items() if a is not None})
        )
        assert np.array_equal(observer(live), fresh)
        for a in (*arrays, path):
            a += rng.uniform(-0.5, 0.5, a.shape)


@pytest.mark.parametrize("n", [2, 5, 47, 48, 120])  # both sides of TREE_FROM: sorted matrix and k-d tree
def test_nearest_neighbours_are_the_closest_others_in_order_with_their_offsets(n):
    from swarm.env.spaces import TREE_FROM, nearest

    assert TREE_FROM == 48
    poses = np.random.default_rng(n).uniform(0.0, 30.0, (n, 3))
    here = poses[:, :2].view(np.complex128)[:, 0]  # a strided view, as the observer passes it
    idx, offsets = nearest(here, 4)
    k = min(4, n - 1)
    assert idx.shape == offsets.shape == (n, k)
    for i in range(n):
        others = [j for j in range(n) if j != i]
        by_distance = sorted(others, key=lambda j: (np.hypot(*(poses[j, :2] - poses[i, :2])), j))
        assert idx[i].tolist() == by_distance[:k]
        assert np.array_equal(offsets[i], here[idx[i]] - here[i])


def test_a_swarm_grown_past_the_tree_threshold_observes_its_neighbours():
    env = parallel_env("wedge", robots=50, max_cycles=20)
    obs, _ = env.reset(seed=0)
    fields = observation_fields(env.options.window, env.options.neighbours)
    present = [k for k, name in enumerate(fields) if name.endswith("_present")]
    while env.agents:
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
    assert len(obs) == 49 and all(np.isfinite(o).all() and (o[present] == 1.0).all() for o in obs.values())


def test_actions_map_each_robots_kinematics_to_the_unit_box_and_back():
    from swarm.env.actions import ActionScale, from_twist, to_twist
    from swarm.sim.kinematics import AckermannLimits, DiffDriveLimits, Fleet

    scale = ActionScale.of(Fleet([DiffDriveLimits(), AckermannLimits(min_speed=-0.5, max_steer=0.6)]))
    v, omega = to_twist(np.array([[-1.0, -1.0], [-1.0, -1.0]]), scale)
    assert v.tolist() == [-1.0, -0.5]  # a diff drive reverses at full speed, a car at its min_speed
    assert omega[0] == pytest.approx(-1.0 / 0.15) and omega[1] == pytest.approx(-0.5 * np.tan(-0.6) / 0.3)
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (2, 2))
    back = from_twist(*to_twist(actions, scale), scale, steer_held=np.zeros(2))
    assert np.allclose(back, actions)
    assert to_twist(np.array([[3.0, 0.0], [0.0, 0.0]]), scale)[0][0] == 1.0  # clipped to the box


def test_the_policy_drives_its_robots_and_the_leader_keeps_to_its_route():
    env = parallel_env("pattern_open", max_cycles=150, set=QUICK)
    env.reset(seed=0)
    start = env.run.world.pose.copy()
    for _ in range(150):
        env.step({a: np.zeros(2, np.float32) for a in env.agents})
    moved = np.hypot(*(env.run.world.pose[:, :2] - start[:, :2]).T)
    assert moved[0] > 0.3 and moved[1:].max() < 1e-6  # the followers were told to stand still
    leader = parallel_env("pattern_open", controlled="leader", max_cycles=100, set=QUICK)
    leader.reset(seed=0)
    for _ in range(100):
        leader.step({"robot_0": np.array([1.0, 0.0], np.float32)})
    pose = leader.run.world.pose
    assert pose[0, 0] - start[0, 0] > 0.5 and abs(pose[0, 1] - start[0, 1]) < 1e-6  # straight ahead


def test_roles_change_with_leadership_and_the_agent_set_stays():
    # the lead moves at cycle 288 (measured: robot_0, then robot_1; robot_2 at 541)
    env = parallel_env("handover_schedule", max_cycles=400, set={**QUICK, "leadership.rotate_every": 2.5})
    obs, _ = env.reset(seed=0)
    leaders, column = set(), FIELD["is_leader"]
    while env.agents:
        actions = heuristic_policy(env)
        leading = [agent for agent, o in obs.items() if o[column] == 1.0]  # as the agents saw it
        obs, rewards, _, _, infos = env.step(actions)
        assert sorted(obs) == env.possible_agents
        for agent in leading:
            leaders.add(agent)
            assert agent not in actions  # the heuristic leaves the leader to its route
            assert not infos[agent]["controlled"] and rewards[agent] == 0.0
        for o in obs.values():
            assert o[FIELD["is_controlled"]] == 1.0 - o[column]
    assert len(leaders) >= 2, leaders


def test_rewards_add_up_from_the_terms_the_info_breaks_down():
    env = parallel_env("experiment1", max_cycles=300, set=QUICK, lost_distance=None)
    env.reset(seed=0)
    total, errors = 0.0, []
    while env.agents:
        _, rewards, _, _, infos = env.step(
            {"robot_1": np.array([0.0, 0.5], np.float32)}
        )  # turning on the spot
        info = infos["robot_1"]
        terms = info["r_formation"] + info["r_progress"] + info["r_collision"] + info["r_effort"]
        assert rewards["robot_1"] == pytest.approx(terms)
        assert info["r_effort"] == pytest.approx(-0.05 * 0.125 * 0.01)  # mean(a²) = 0.125, 10 ms
        assert info["r_formation"] == pytest.approx(-info["formation_error"] * 0.01)
        errors.append(info["formation_error"])
        total += rewards["robot_1"]
    assert errors[-1] > 0.5 > 0.05 > errors[0]  # it fell behind
    assert total < -0.5


def test_a_lost_robot_or_too_many_collisions_terminate_and_the_time_limit_truncates():
    env = parallel_env("experiment1", max_cycles=500, set=QUICK, lost_distance=0.3)
    env.reset(seed=0)
    while env.agents:
        _, _, terminations, truncations, infos = env.step({"robot_1": np.zeros(2, np.float32)})
    assert terminations == {"robot_1": True} and truncations == {"robot_1": False}
    assert infos["robot_1"]["ended"] == "lost" and infos["robot_1"]["formation_error"] > 0.3
    ram = parallel_env("experiment1", max_cycles=1000, set=QUICK, collision_limit=1)  # the follower is behind
    ram.reset(seed=0)
    while ram.agents:
        _, _, terminations, _, infos = ram.step({"robot_1": np.array([1.0, 0.0], np.float32)})
    assert terminations == {"robot_1": True} and infos["robot_1"]["ended"] == "collisions"
    assert infos["robot_1"]["collisions"] == 1 and infos["robot_1"]["r_collision"] == -1.0
    short = parallel_env("experiment1", max_cycles=5, set=QUICK)
    short.reset(seed=0)
    for _ in range(5):
        _, _, terminations, truncations, _ = short.step({})
    assert truncations == {"robot_1": True} and terminations == {"robot_1": False} and short.agents == []


def test_symbols_travel_over_zenoh_when_asked():
    env = parallel_env("relay", max_cycles=60, set={**QUICK, "comms.transport": "zenoh"})
    try:
        env.reset(seed=0)
        assert type(env.run.network).__name__ == "ZenohNetwork"
        while env.agents:
            env.step(heuristic_policy(env))
        slots = [len(view.brain.slots) for view in env.run.follower_brains()]
        assert len(slots) == 4 and min(slots) > 0  # every follower rebuilt the leader's path from symbols
    finally:
        env.close()
    assert env.run is None


def test_rgb_array_frames_and_a_headless_human_window():
    env = quick("wedge", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8 and frame.min() < frame.max()
    env.close()
    human = quick("pattern_open", render_mode="human")
    human.reset(seed=0)
    assert human.render() is None
    human.close()
    with pytest.warns(UserWarning, match="render_mode"):
        assert quick("wedge").render() is None


def test_supersuit_vector_envs_run_it_in_several_processes():
    import supersuit as ss

    vec = ss.pettingzoo_env_to_vec_env_v1(quick("wedge", max_cycles=8))
    envs = ss.concat_vec_envs_v1(vec, 2, num_cpus=2, base_class="gymnasium")
    try:
        obs, _ = envs.reset(seed=0)
        assert obs.shape == (2 * 5, len(observation_fields(8, 4)))
        ended = []
        for _ in range(12):  # past an episode's end: the vector env resets it
            # SuperSuit's action_space is one agent's (gymnasium 1.x would call it single_action_space)
            actions = np.stack([envs.action_space.sample() for _ in range(envs.num_envs)])
            obs, rewards, _, truncations, _ = envs.step(actions)
            ended.append(bool(truncations.all()))
        assert ended.index(True) == 7 and ended.count(True) == 1  # the 8th step ends both episodes
        assert obs.shape == (10, 41) and rewards.shape == (10,) and np.isfinite(rewards).all()
        assert type(envs).__name__ == "ProcConcatVec"  # two worker processes
    finally:
        envs.close()


def _run(name, overrides, seconds, out):
    """A ``seconds``-long run of ``name`` logged into ``out``: its metrics and every robot's true
    pose at each 0.1 s (the log's poses, 20 a second with 10 ms ticks, 10 with 0.1 s ones)."""
    sc = load(name, [*BASE_SET, "output.log=true", *overrides, f"duration={seconds}"])
    metrics = execute(Run(sc, out), progress=False)
    t, poses = read_log(out / "run.mcap").poses()
    tenths = np.isclose(t * 10, np.round(t * 10), atol=1e-6)
    return metrics, poses[tenths]


def test_fast_physics_steps_mpes_dt_and_keeps_the_shipped_ticks_paths(tmp_path):
    """``physics="fast"`` (0.1 s ticks, one substep) is the same simulator on coarser ticks: over
    12 s of wedge every robot's true path stays within 0.15 m of the shipped 10 ms ticks' (measured:
    0.07 m for the leader, 0.11 m for the followers, which answer a tick later), and the followers'
    end-to-end error is the same within 0.015 m (measured: 0.021 and 0.029 m; over 20 s, 0.0248 m
    both)."""
    env = quick("wedge", physics="fast")
    assert env.scenario.world.dt == 0.1 and env.scenario.world.substeps == 1 and env.step_s == 0.1
    assert quick("wedge", physics="fast", set={"world.substeps": 3}).scenario.world.substeps == 3  # set wins
    parallel_api_test(env, num_cycles=15)
    shipped, shipped_paths = _run("wedge", (), 12.0, tmp_path / "shipped")
    fast, fast_paths = _run("wedge", PHYSICS["fast"], 12.0, tmp_path / "fast")
    assert shipped_paths.shape == fast_paths.shape == (121, 6, 3)  # t = 0, 0.1, ..., 12 s
    apart = np.hypot(*(shipped_paths[:, :, :2] - fast_paths[:, :, :2]).transpose(2, 0, 1))
    assert apart.max() < 0.15, apart.max(axis=0)
    assert np.hypot(*(shipped_paths[-1, :, :2] - shipped_paths[0, :, :2]).T).min() > 3.0  # they moved
    errors = [m["summary"]["end_to_end_rms_m"] for m in (shipped, fast)]
    assert errors[1] == pytest.approx(errors[0], abs=0.015) and errors[0] < 0.05, errors


@pytest.mark.slow
def test_the_built_in_controller_as_a_policy_keeps_the_wedge_in_formation():
    """Measured: mean 1.6 cm, worst 5.5 cm over 8 s (zero actions: mean 1.7 m); stated with margin.

    (Over 15 s, as before: mean 1.5 cm, worst 5.5 cm, zero actions 3.5 m; the bounds are unchanged.)"""
    env = parallel_env("wedge", max_cycles=800, lost_distance=None, collision_limit=None)
    env.reset(seed=0)
    errors = []
    while env.agents:
        _, _, _, _, infos = env.step(heuristic_policy(env))
        errors.append([info["formation_error"] for info in infos.values()])
    errors = np.array(errors)
    assert errors.mean() < 0.05 and errors.max() < 0.15, (errors.mean(), errors.max())


def test_the_env_bench_prints_ratios_against_mpe(capsys):
    from swarm.bench.env_bench import bench_env, format_env

    result = bench_env((3,), seconds=0.05)
    assert re.fullmatch(r"mpe2\.simple_spread_v\d+", result["mpe"]["module"])
    assert f"beside {result['mpe']['module']} (mpe2 {result['mpe']['version']})" in format_env(result)
    row = result["sizes"][0]
    assert row["ours"]["steps_per_s"] > 0 and row["mpe"]["steps_per_s"] > 0 and row["ratio"] > 0
    assert row["ticks"] == 10 and row["step_s"]["ours"] == pytest.approx(row["step_s"]["mpe"])  # equal time
    per_step = row["ours"]["steps_per_s"] / row["mpe"]["steps_per_s"]
    assert row["ratio"] == pytest.approx(per_step) and row["ratio_per_tick"] > 0
    assert 0 < row["env_share"] < 1
    assert "ours/MPE" in format_env(result)


def test_the_env_bench_times_fast_physics_and_ours_batched_over_the_cores():
    from swarm.bench.env_bench import bench_env, format_env

    result = bench_env((3,), seconds=0.05, physics="fast", batch=(2,))
    row = result["sizes"][0]
    assert row["physics"] == "fast" and row["dt"] == 0.1 and row["ticks"] == 1  # one tick is MPE's dt
    assert [b["via"] for b in row["batched"]] == ["supersuit", "swarm"]  # SuperSuit's and ours, side by side
    for batched in row["batched"]:
        assert batched["copies"] == 2 and batched["workers"] == min(2, os.cpu_count())
        assert batched["env_steps"] % 2 == 0 and batched["env_steps_per_s"] > 0 and batched["ratio_mpe"] > 0
    shown = format_env(result)
    assert "physics: fast" in shown and "ours batched" in shown and "swarm.env.vector_env" in shown


@pytest.mark.skipif(not hasattr(pettingzoo, "register"), reason="PettingZoo before 1.28 has no registry")
def test_every_shipped_scenario_is_made_through_pettingzoos_registry_in_both_forms():
    ids = swarm_env.register_scenarios()
    assert ids == [swarm_env.registry_id(name) for name in sorted(shipped())]
    for name in ("relay", "wedge"):
        made = pettingzoo.make("parallel", f"swarm/{name}-v0", max_cycles=3, set=QUICK)
        direct = quick(name, max_cycles=3)
        assert isinstance(made, swarm_env.SwarmEnv) and made.scenario.name == direct.scenario.name
        assert made.possible_agents == direct.possible_agents and made.max_cycles == 3
        assert same(rollout(made, 5, 3), rollout(direct, 5, 3))
        aec = pettingzoo.make("aec", f"swarm/{name}-v0", set=QUICK)
        assert isinstance(aec, pettingzoo.AECEnv) and aec.unwrapped.scenario.name == direct.scenario.name


def test_max_steps_is_an_alias_of_pettingzoos_max_cycles():
    assert parallel_env("wedge", max_steps=7, set=QUICK).max_cycles == 7
    with pytest.raises(TypeError, match="not both"):
        parallel_env("wedge", max_cycles=3, max_steps=3)


def test_pettingzoos_max_cycles_test_passes_on_the_versioned_module():
    from swarm.env import swarm_v0

    assert swarm_v0.parallel_env().metadata["name"] == "swarm_v0"
    max_cycles_test(swarm_v0)


@pytest.mark.slow
@pytest.mark.realtime  # paced by the wall clock, however fast the env: beside the other real-time tests
@pytest.mark.xdist_group("realtime")
def test_pettingzoos_performance_benchmark_runs(capsys, monkeypatch):
    """PettingZoo's own benchmark (5 s of AEC turns by its clock): it runs to the end on our env and reports.

    Its clock runs twenty times fast here, so that the 5 s are 0.25 s of turns (a few episodes of
    50 cycles, resets included): what is checked is that it runs through and reports, not how fast.
    """
    import importlib
    import time
    import types

    bench = importlib.import_module("pettingzoo.test.performance_benchmark")  # the module, not its function
    monkeypatch.setattr(bench, "time", types.SimpleNamespace(time=lambda: 20.0 * time.time()))
    performance_benchmark(quick("wedge", aec=True, max_cycles=50))
    assert "turns per second" in capsys.readouterr().out


def test_raw_env_is_the_aec_form_without_the_order_enforcing_wrapper():
    from pettingzoo.utils.wrappers import OrderEnforcingWrapper

    raw, wrapped = swarm_env.raw_env("wedge", set=QUICK), swarm_env.env("wedge", set=QUICK)
    assert isinstance(raw, pettingzoo.AECEnv) and not isinstance(raw, OrderEnforcingWrapper)
    assert isinstance(wrapped, OrderEnforcingWrapper) and raw.possible_agents == wrapped.possible_agents


def test_a_step_of_rows_is_the_step_of_a_mapping():
    """step_rows (one row per agent, as batching code holds them) steps exactly as step does, to the
    episode's end, and refuses what is not a finite row per agent."""
    rows, mapping = quick("relay", max_cycles=4), quick("relay", max_cycles=4)
    rows.reset(seed=3)
    mapping.reset(seed=3)
    rng = np.random.default_rng(0)
    agents = mapping.possible_agents
    for _ in range(4):
        actions = rng.uniform(-1.5, 1.5, (len(agents), 2))  # past the box too: both clip
        obs, rewards, ended, truncated, infos = rows.step_rows(actions)
        want = mapping.step(dict(zip(agents, actions, strict=True)))
        assert np.array_equal(obs, np.stack([want[0][a] for a in agents]))
        assert rewards.tolist() == [want[1][a] for a in agents]
        assert [ended] * len(agents) == [want[2][a] for a in agents]
        assert [truncated] * len(agents) == [want[3][a] for a in agents]
        assert infos == [want[4][a] for a in agents]
    assert truncated and rows.agents == mapping.agents == []
    rows.reset(seed=3)
    with pytest.raises(ValueError, match="rows of two finite numbers"):
        rows.step_rows(np.zeros((len(agents) - 1, 2)))
    with pytest.raises(ValueError, match="rows of two finite numbers"):
        rows.step_rows(np.full((len(agents), 2), np.inf))
    rows.close()
    mapping.close()
