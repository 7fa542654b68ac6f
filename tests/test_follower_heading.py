"""A follower's formation heading: read from the stream's path (no lag in a bend, no turn as the leader
brakes), and turned by what its range-and-bearing sensor sees of the leader's track."""

import math

import numpy as np
import pytest

from agents.eightstar import StarCodec
from agents.estimator import EstimatorConfig, LeaderEstimator
from agents.follower import FollowerBrain
from agents.leader import LeaderBrain, symbols_key
from agents.pursuit import PursuitConfig
from comms.bus import LocalNetwork

PERIOD = 0.1
OFFSET = (-1.5, 0.0)  # the follower's slot, 1.5 m behind the leader's (the origin)


def leader_and_follower():
    network = LocalNetwork()
    estimator = LeaderEstimator(EstimatorConfig("fused", 0.0))
    leader = LeaderBrain(0, StarCodec(feedback=True), estimator, network.connect(), "t", period=PERIOD)
    follower = FollowerBrain(
        1, leader.codec, network.connect(), symbols_key("t", 0), (0.0, 0.0, 0.0), OFFSET, PursuitConfig()
    )
    return leader, follower


def test_in_a_steady_bend_the_heading_does_not_lag():
    """About 0.5 m/s on a 10 m circle: the stream's velocity direction, averaged over 0.2 m of travel,
    lags the leader's own estimate of where it heads by 0.02 rad; the tangent of the stream's path
    does not."""
    leader, follower = leader_and_follower()
    v, omega = 0.5, 0.05
    for k in range(1, 301):  # 1 s speeding up along x, then 29 s on the circle
        t = k * PERIOD
        leader.on_imu(t, [v, 0.0] if k <= 10 else [0.0, v * omega], 0.0 if k <= 10 else omega)
        leader.tick()
        follower.receive()
    vx, vy = leader.estimator.path.state()[2]
    assert follower.flock._heading == pytest.approx(math.atan2(vy, vx), abs=0.003)


def test_a_braking_leaders_last_samples_do_not_turn_the_formation():
    """Straight at 0.3 rad (between two of the codec's directions), then braking to a stop: the
    codec's quantisation turns the velocity's direction at low speed; the heading stays the path's."""
    leader, follower = leader_and_follower()
    for k in range(1, 221):  # 1 s turning on the spot, 1 s speeding up to 0.5 m/s, 16 s cruising, 2 s braking
        t = k * PERIOD
        accel = 0.0 if k <= 10 else 0.5 if k <= 20 else (-0.25 if k > 200 else 0.0)
        leader.on_imu(t, [accel, 0.0], 0.3 if k <= 10 else 0.0)
        leader.tick()
        follower.receive()
    assert float(np.hypot(*follower.flock._stream.velocity)) < 0.05  # it stopped
    assert follower.flock._heading == pytest.approx(0.3, abs=0.003)  # the velocity's direction: 0.006 off


def test_the_sightings_turn_the_formation_by_the_turn_between_the_streams_view_and_the_robots_own():
    """The follower sees its leader's track turned by 0.03 rad against where the stream puts it (its
    own gyro has drifted so far from the leader's): after some 10 m of a bend it turns its view of
    the formation by that much; a translation alone (the correction) could not."""
    leader, follower = leader_and_follower()
    drift = 0.03
    c, s = math.cos(drift), math.sin(drift)
    v, omega = 0.5, 0.05
    for k in range(1, 401):
        t = k * PERIOD
        leader.on_imu(t, [v, 0.0] if k <= 10 else [0.0, v * omega], 0.0 if k <= 10 else omega)
        leader.tick()
        follower.receive()
        if k > 10:
            where = follower.flock._stream.position - np.array(OFFSET)  # the leader, in the follower's frame
            seen = np.array([[c * where[0] - s * where[1] + 0.2, s * where[0] + c * where[1] - 0.1]])
            follower.see(0, t, seen, np.zeros((1, 2)), tau=5.0)
    assert follower.flock.turn[0] == pytest.approx(drift, abs=0.003)
