"""Brains know their own pose from their own odometry: with modelled odometry no brain gets the truth."""

from pathlib import Path

import numpy as np
import pytest

from agents.robot import RobotAgent
from swarm.run import runner as runner_module
from swarm.run.runner import Run
from swarm.scenario import spec as scenario

SHORT = ["comms.transport=local", "output.log=false", "output.plot=false", "imu.preset=noiseless"]


def test_with_typical_odometry_every_brain_input_is_odometry_and_drifts_from_the_truth(monkeypatch):
    """Every odometry reading a brain takes (deciding, or between decisions) and every pose the
    pursuit tracks from is that tick's odometry, never the truth."""
    seen = {"odometry": [], "pursuit": []}
    on_odometry = RobotAgent.on_odometry

    def spy_odometry(self, t, pose, velocity_body):
        seen["odometry"].append((self.robot, np.array(pose, dtype=float)))
        return on_odometry(self, t, pose, velocity_body)

    pursuit = runner_module.pursuit_commands

    def spy_pursuit(poses, *args):
        seen["pursuit"].append(np.array(poses, dtype=float))
        return pursuit(poses, *args)

    monkeypatch.setattr(RobotAgent, "on_odometry", spy_odometry)
    monkeypatch.setattr(runner_module, "pursuit_commands", spy_pursuit)
    # estimator fused: every brain's pose is its odometry's (with odometry, its own fused pose: below)
    overrides = ["odometry.preset=typical", "estimator.mode=fused", "leadership.crashes=[]"]
    sc = scenario.load("relay", [*SHORT, *overrides])
    run = Run(sc, Path("unused"), duration=12.0)
    readings, differed = set(), False
    try:
        while run.world.t < 12.0 - 1e-9:
            seen["odometry"].clear()
            seen["pursuit"].clear()
            odometry, truth = run.odometry.poses().copy(), run.world.pose.copy()  # what this tick starts at
            run.step()
            for robot, pose in seen["odometry"]:
                assert np.array_equal(pose, odometry[robot])
                readings.add(robot)
                differed |= not np.array_equal(pose, truth[robot])
            for tracked in seen["pursuit"]:
                assert np.array_equal(tracked, odometry)
        assert np.abs(odometry[:, :2] - truth[:, :2]).max() > 0.01  # the odometry has left the truth
        assert readings == set(range(run.n)) and differed and seen["pursuit"]
        assert not np.array_equal(seen["pursuit"][-1], truth)
        report = run.metrics("complete")["odometry"]
        assert report["preset"] == "typical" and report["rms_m"] > 0.0
    finally:
        run.close()


def test_perfect_odometry_is_the_truth_and_reports_nothing():
    sc = scenario.load("relay", [*SHORT, "odometry.preset=perfect", "leadership.crashes=[]"])
    run = Run(sc, Path("unused"), duration=3.0)
    try:
        for _ in range(300):
            run.step()
        assert run.odometry.poses() is run.world.pose
        assert "odometry" not in run.metrics("complete")
    finally:
        run.close()


def test_a_leader_that_fuses_its_odometry_does_not_drift_with_its_accelerometer():
    """A robot standing still with a 0.05 m/s² accelerometer offset it never calibrated: integrated
    twice that is 10 m in 20 s (``fused``); fused with its wheels, which do not turn, it is nothing."""
    from agents.estimator import EstimatorConfig, LeaderEstimator

    ends = {}
    for mode in ("fused", "odometry"):
        est = LeaderEstimator(EstimatorConfig(mode, calibrate_s=0.0))
        est.push_odometry(0.0, (0.0, 0.0, 0.0), 0.0)
        for k in range(1, 201):  # 20 s: the odometry at 100 Hz, the IMU at 10 Hz
            for j in range(1, 11):
                est.push_odometry(0.1 * (k - 1) + 0.01 * j, (0.0, 0.0, 0.0), 0.0)
            est.push(0.1 * k, [0.05, 0.0], 0.0)
        ends[mode] = est.position.copy()
    assert ends["fused"][0] > 9.0  # the offset integrated twice
    assert np.hypot(*ends["odometry"]) < 0.1


def test_a_follower_that_sees_its_leader_elsewhere_moves_its_slot_by_the_difference():
    """The stream says the leader is at the origin; the follower's range-and-bearing sensor sees it
    half a metre further on: after a few time constants the slot has moved half a metre too."""
    from agents.eightstar import StarCodec
    from agents.estimator import EstimatorConfig
    from agents.follower import FollowerBrain
    from agents.leader import LeaderBrain, symbols_key
    from agents.pursuit import PursuitConfig
    from comms.bus import LocalNetwork

    network = LocalNetwork()
    codec = StarCodec(feedback=True)
    leader = LeaderBrain(0, codec, EstimatorConfig("fused", 0.0), network.connect(), "t", period=0.1)
    start = (-1.0, 1.0, 0.0)  # in its slot, one metre back and one to the left of the leader
    follower = FollowerBrain(
        1, codec, network.connect(), symbols_key("t", 0), start, (-1.0, 1.0), PursuitConfig()
    )
    for k in range(1, 101):  # 10 s standing still, the leader seen 0.5 m ahead of where it is said to be
        leader.on_imu(0.1 * k, [0.0, 0.0], 0.0)
        leader.tick()
        follower.receive()
        follower.see(0, 0.1 * k, [[0.5, 0.0]], [[0.0, 0.0]], tau=2.0)
    assert follower.correction[0].tolist() == pytest.approx([0.5, 0.0], abs=0.01)
    assert follower.slot[0].tolist() == pytest.approx([-0.5, 1.0], abs=0.01)


def test_range_and_bearing_readings_reach_the_followers_in_a_run():
    hosted = ["estimator.mode=fused"]  # followers that do not fuse their own pose are hosted together
    sc = scenario.load(
        "wedge", [*SHORT, "follower.correction=range_bearing", "odometry.preset=typical", *hosted]
    )
    run = Run(sc, Path("unused"), duration=8.0)
    try:
        for _ in range(800):
            run.step()
        assert run.readings is not None and len(run.readings) > 0
        assert np.abs(run.flock.correction).max() > 0.0  # the hosted followers took their readings
    finally:
        run.close()


def test_with_the_gyro_heading_a_wheel_heading_that_is_off_does_not_turn_the_pose():
    """A car with a steering trim: its wheels say it turns 0.01 rad every step while its gyro (and
    the truth) say straight. The default filter follows the wheels at low frequency; ``GYRO_HEADING``
    keeps the gyro's heading, and the pose goes straight on."""
    from agents.odometry_fusion import GYRO_HEADING, FusionBank, FusionConfig

    poses = {}
    for name, config in (("default", FusionConfig()), ("gyro", GYRO_HEADING)):
        fusion = FusionBank([(0.0, 0.0, 0.0)], speed0=[0.5], config=config)
        for k in range(1, 201):  # 20 s at 0.5 m/s
            fusion.push_odometry(0.1 * k, [0.05], [0.01])
            fusion.push_imu(0.1 * k, [[0.0, 0.0]], [0.0])
        poses[name] = fusion.poses()[0]
    assert abs(poses["default"][2]) > 1.0  # it took the wheels' 2 rad
    assert poses["gyro"].tolist() == pytest.approx([10.0, 0.0, 0.0], abs=1e-3)  # the first step: the wheels'
    assert poses["gyro"][2] == 0.0


def test_with_the_odometry_estimator_followers_track_from_their_wheels_along_their_gyro():
    """Every follower's pursuit starts from the pose its own brain fused (never the truth, nor its
    raw odometry), and an Ackermann car's fused heading is far nearer the truth than its wheels'."""
    seen = []
    pursuit = runner_module.pursuit_commands

    def spy_pursuit(poses, *args):
        own = {robot: agent.pose.copy() for robot, agent in run.agents.items() if robot != run.lead}
        seen.append((np.array(poses, dtype=float), own))
        return pursuit(poses, *args)

    sc = scenario.load(
        "wedge", [*SHORT, "imu.preset=datasheet", "odometry.preset=typical", "estimator.mode=odometry"]
    )
    run = Run(sc, Path("unused"), duration=20.0, host_followers=False)  # a brain each, to look into
    runner_module.pursuit_commands = spy_pursuit
    try:
        for _ in range(2000):
            run.step()
        tracked, own = seen[-1]
        odometry = run.odometry.poses()
        assert len(own) == run.n - 1
        for robot, pose in own.items():
            assert np.array_equal(tracked[robot], pose) and not np.array_equal(pose, odometry[robot])
        cars = [i for i, r in enumerate(sc.expanded_robots()) if r.kind == "ackermann"]
        truth = run.world.pose
        for car in cars:
            fused = abs(run.agents[car].pose[2] - truth[car, 2])
            wheels = abs(odometry[car, 2] - truth[car, 2])
            assert fused < 0.02 < 0.1 < wheels
    finally:
        runner_module.pursuit_commands = pursuit
        run.close()


def _braking_follower(slot):
    """A leader that drives straight at 0.5 m/s, brakes to a crawl and gets a sideways kick (what
    a codec's quantised direction does to a braking stream): its follower in ``slot``."""
    from agents.eightstar import StarCodec
    from agents.estimator import EstimatorConfig
    from agents.follower import FollowerBrain
    from agents.leader import LeaderBrain, symbols_key
    from agents.pursuit import PursuitConfig
    from comms.bus import LocalNetwork

    network = LocalNetwork()
    codec = StarCodec(feedback=True)
    leader = LeaderBrain(0, codec, EstimatorConfig("fused", 0.0), network.connect(), "t", period=0.1)
    follower = FollowerBrain(
        1, codec, network.connect(), symbols_key("t", 0), (*slot, 0.0), slot, PursuitConfig()
    )
    accel = [[0.5, 0.0]] * 10 + [[0.0, 0.0]] * 20 + [[-2.0, 0.0]] * 2 + [[0.0, 1.0]] + [[0.0, 0.0]] * 3
    for k, a in enumerate(accel, start=1):
        leader.on_imu(0.1 * k, a, 0.0)
        leader.tick()
        follower.receive()
    return follower


def test_a_braking_leader_hardly_turns_the_formation():
    """The direction of a crawling stream (here 0.12 m/s, 54° off) is mostly the codec's error:
    weighted by the travel it turns the formation by a fifth of that, and a slot 3 m behind moves
    half a metre, not 2.7 m as when the formation took the direction whole."""
    follower = _braking_follower((-3.0, 0.0))
    assert follower.flock._heading < 0.25
    assert np.hypot(*(follower.slot[0] - follower.leader_path[-1] - [-3.0, 0.0])) < 1.0


def test_a_robot_past_a_slot_that_stopped_backs_into_it():
    """Overshot by 0.3 m when the formation stopped: a diff drive and a car both reverse into the slot
    (a car looping round at full lock would swing metres wide), and come to rest in it."""
    from agents.pursuit import PursuitConfig, pursuit_command
    from swarm.sim.kinematics import unicycle_step

    for config in (PursuitConfig(), PursuitConfig(max_speed=1.5, min_turning_radius=0.44)):
        pose = np.array([0.3, 0.05, 0.0])
        v, _ = pursuit_command(pose, np.zeros(2), np.zeros(2), config)
        assert v < 0.0
        worst = 0.0
        for _ in range(500):  # 5 s at 100 Hz
            v, w = pursuit_command(pose, np.zeros(2), np.zeros(2), config)
            pose = unicycle_step(pose, v * 0.01, w * 0.01, 1.0)
            worst = max(worst, float(np.hypot(*pose[:2])))
        assert np.hypot(*pose[:2]) < 0.1 and worst < 0.35


def test_a_silent_stream_and_a_robot_far_from_where_it_is_expected_are_not_drift():
    """After the leader's stream stops (a crash), and for a neighbour seen 2 m off (rejoining after a
    reboot), the correction stays where it was."""
    from agents.eightstar import StarCodec
    from agents.estimator import EstimatorConfig
    from agents.follower import FollowerBrain
    from agents.leader import LeaderBrain, symbols_key
    from agents.pursuit import PursuitConfig
    from comms.bus import LocalNetwork

    network = LocalNetwork()
    codec = StarCodec(feedback=True)
    leader = LeaderBrain(0, codec, EstimatorConfig("fused", 0.0), network.connect(), "t", period=0.1)
    follower = FollowerBrain(
        1, codec, network.connect(), symbols_key("t", 0), (-1.0, 1.0, 0.0), (-1.0, 1.0), PursuitConfig()
    )
    for k in range(1, 11):
        leader.on_imu(0.1 * k, [0.0, 0.0], 0.0)
        leader.tick()
        follower.receive()
    follower.see(0, 1.0, [[1.0, 0.0]], [[-1.0, 0.0]], tau=0.1)  # a neighbour 2 m off: not drift
    assert follower.correction[0].tolist() == [0.0, 0.0]
    follower.see(0, 1.1, [[0.2, 0.0]], [[0.0, 0.0]], tau=0.1)  # near: taken
    assert follower.correction[0].tolist() == pytest.approx([0.2, 0.0])
    follower.see(0, 1.7, [[0.4, 0.0]], [[0.0, 0.0]], tau=0.1)  # the stream silent 0.7 s
    assert follower.correction[0].tolist() == pytest.approx([0.2, 0.0])


def test_a_robot_with_no_wheel_odometry_estimates_from_its_imu_alone():
    """experiment2's person has no wheels: its estimator is ``fused`` while its car fuses its
    wheels with its gyro, and only the car's brain keeps a pose of its own."""
    from swarm.scenario.configs import agent_configs

    sc = scenario.load("experiment2", [*SHORT, "imu.preset=datasheet"])
    assert sc.estimator.mode == "odometry" and [r.odometry for r in sc.expanded_robots()] == [False, True]
    run = Run(sc, Path("unused"), duration=4.0, host_followers=False)  # a brain each, to look into
    try:
        assert [c.estimator.mode for c in agent_configs(sc, run.world.fleet, run.poses0, run.offsets)] == [
            "fused",
            "odometry",
        ]
        for _ in range(400):
            run.step()
        person, car = run.agents[0], run.agents[1]
        assert person.estimator.own_pose() is None and car.estimator.own_pose() is not None
    finally:
        run.close()


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "correction", "bound"),
    [("wedge", "none", 0.5), ("wedge", "range_bearing", 0.10), ("relay", None, 0.15)],
    ids=["wedge-open-loop", "wedge-corrected", "relay"],
)
def test_the_loop_holds_the_goals_of_honest_sensing(name: str, correction: str | None, bound: float):
    """Issue 19's goals, one seed each, with the shipped defaults (typical odometry, the odometry
    estimator, datasheet IMU): wedge end-to-end within 0.5 m without the correction and 0.10 m
    with it; relay (which turns the correction on) within 0.15 m formation RMS through its
    handovers and crash, with no robot contact, and its crash (in a bend) cheap. (One run each, so
    that the workers share them.)"""
    quiet = ["comms.transport=local", "output.log=false", "output.plot=false"]
    sets = [] if correction is None else [f"follower.correction={correction}"]
    sc = scenario.load(name, [*quiet, *sets])
    run = Run(sc, Path("unused"), seed=11 if name == "wedge" else None)
    try:
        for _ in range(round(sc.duration / sc.world.dt)):
            run.step()
        report = run.metrics("complete")
    finally:
        run.close()
    if name == "wedge":
        assert report["summary"]["end_to_end_rms_m"] < bound
        return
    assert sc.follower.correction == "range_bearing"
    leadership = report["leadership"]
    assert leadership["formation"]["rms_m"] < bound and len(leadership["handovers"]) == 3
    assert report["collisions"]["robot"] == 0
    # The leader crashes in a bend: the robot in its rank, which heads as it did, takes over (its
    # score loses nothing for the turn), so the frame the followers hold hardly turns. Robot 3, a
    # rank behind, took over before, with a 4.6° step and a 0.25 m transient.
    crash = next(h for h in leadership["handovers"] if h["reason"] == "crash")
    assert (crash["from"], crash["robot"]) == (1, 2), crash
    assert abs(crash["heading_step_deg"]) < 1.0 and crash["transient_m"] < 0.10, crash
