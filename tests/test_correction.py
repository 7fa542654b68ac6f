"""The range-and-bearing correction (agents.flock.FollowerFlock.see) estimates a follower's own drift,
not the tracking lag of the robots it sees (docs/sensing.md, "Closing the loop")."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agents.eightstar import StarCodec
from agents.estimator import EstimatorConfig
from agents.flock import OWN
from agents.follower import FollowerBrain
from agents.leader import LeaderBrain, symbols_key
from agents.pursuit import PursuitConfig
from comms.bus import LocalNetwork
from swarm.run.runner import Run
from swarm.scenario import spec as scenario

QUIET = ["comms.transport=local", "output.log=false", "output.plot=false"]


def _pair(offset: tuple[float, float]) -> tuple[LeaderBrain, FollowerBrain]:
    network = LocalNetwork()
    codec = StarCodec(feedback=True)
    leader = LeaderBrain(0, codec, EstimatorConfig("fused", 0.0), network.connect(), "t", period=0.1)
    follower = FollowerBrain(
        1, codec, network.connect(), symbols_key("t", 0), (*offset, 0.0), offset, PursuitConfig()
    )
    return leader, follower


def _drive(lag: float, drift: tuple[float, float]) -> np.ndarray:
    """A leader at 0.5 m/s along x; the follower (slot 2 m behind it) trails its slot by ``lag`` and
    sees the robot between them (slot 1 m behind the leader) trailing its own slot by as much, and
    ``drift`` further on than the symbols put it (what its own odometry drifted). Its correction."""
    leader, follower = _pair((-2.0, 0.0))
    for k in range(1, 81):  # 8 s: 1 s speeding up to 0.5 m/s, then steady
        t = 0.1 * k
        leader.on_imu(t, [0.5 if k <= 10 else 0.0, 0.0], 0.0)
        leader.tick()
        follower.receive()
        if k <= 20:
            continue
        slot = follower.slot[0] - follower.correction[0]  # where the symbols put its slot
        own = follower.slot[0] - np.array([lag, 0.0])
        neighbour = slot + np.array([1.0 - lag, 0.0]) + drift
        follower.see(0, t, [neighbour, own], [(-1.0, 0.0), OWN[0]], tau=1.0)
    return follower.correction[0].copy()


def test_a_neighbour_trailing_its_slot_as_the_follower_trails_its_own_is_no_drift():
    assert np.hypot(*_drive(lag=0.05, drift=(0.0, 0.0))) < 0.005  # was 0.05: the neighbour's lag


def test_a_neighbour_seen_off_its_slot_by_more_than_its_lag_moves_the_slot_by_the_difference():
    assert _drive(lag=0.05, drift=(0.0, 0.1)).tolist() == pytest.approx([0.0, 0.1], abs=0.005)


def test_standing_a_neighbour_is_no_drift_but_the_leader_is():
    """A standing formation: a neighbour stands where it stopped (within its stop radius), which
    says nothing of the follower's drift; the leader is the formation's reference."""
    leader, follower = _pair((-2.0, 0.0))
    for k in range(1, 11):
        leader.on_imu(0.1 * k, [0.0, 0.0], 0.0)
        leader.tick()
        follower.receive()
    own = follower.slot[0].copy()
    follower.see(0, 1.0, [[-0.8, 0.0], own], [(-1.0, 0.0), OWN[0]], tau=0.1)  # 0.2 m on
    assert follower.correction[0].tolist() == [0.0, 0.0]
    follower.see(0, 1.1, [[0.2, 0.0], own], [(0.0, 0.0), OWN[0]], tau=0.1)  # the leader 0.2 m on
    assert follower.correction[0].tolist() == pytest.approx([0.2, 0.0])


def test_in_a_wedge_the_ranks_behind_estimate_their_own_drift_not_the_lag_of_the_ranks_ahead():
    """wedge with the correction (seed 3, its first 15 s, straight on at 0.5 m/s): the correction of
    the second and third ranks against what they truly drifted (the one that would put each in its
    true slot), along the leader's heading. Before the ranks ahead's lags were compensated the
    ranks behind took them for their own drift: -0.028 m on average (-0.040 m for the third
    rank); now -0.001 m."""
    sc = scenario.load("wedge", [*QUIET, "follower.correction=range_bearing"])
    run = Run(sc, Path("unused"), seed=3, duration=15.0)
    flock, rows, slots = run.flock, run._hosted, run.offsets
    behind = np.hypot(*(slots[rows] - slots[run.lead]).T) > 2.0  # the second and third ranks
    bias = []
    try:
        for i in range(1500):
            run.step()
            if run.world.t < 5.0 or i % 10:
                continue
            true, own = run.world.pose, run.own_poses()
            lead = true[run.lead]
            c, s = math.cos(lead[2]), math.sin(lead[2])
            slot = lead[:2] + (slots - slots[run.lead]) @ np.array([[c, s], [-s, c]])  # true slots
            turn = true[rows, 2] - own[rows, 2]  # each robot's heading error: its frame to the world's
            gap = slot[rows] - true[rows, :2]
            ct, st = np.cos(turn), np.sin(turn)
            in_own = own[rows, :2] + np.column_stack(
                [ct * gap[:, 0] + st * gap[:, 1], -st * gap[:, 0] + ct * gap[:, 1]]
            )
            ideal = in_own - (flock.slot - flock.correction)  # the correction that would put it there
            miss = flock.correction - ideal
            bias.append(c * miss[:, 0] + s * miss[:, 1])  # along the leader's heading
    finally:
        run.close()
    along = np.mean(bias, axis=0)[behind]
    assert len(along) == 3
    assert abs(along.mean()) < 0.012
