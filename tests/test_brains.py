"""The robot brains over a bus: leader → symbols → follower, bad messages, formations, pursuit."""

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents import fusion_kernels
from agents.eightstar import StarCodec
from agents.estimator import EstimatorConfig, LeaderEstimator
from agents.follower import FollowerBrain
from agents.formation import formation_offsets
from agents.hosting import FlockHost
from agents.leader import LeaderBrain, symbols_key
from agents.messages import SymbolMessage, decode_symbols, encode_symbols
from agents.pursuit import PursuitConfig, pursuit_command
from agents.robot import AgentConfig, RobotAgent
from comms.bus import LocalNetwork
from comms.wire import decode

CODEC = StarCodec(feedback=True)


def leader_and_follower(start=(0.0, 0.0, 0.0), offset=(0.0, 0.0)):
    network = LocalNetwork()
    leader = LeaderBrain(0, CODEC, EstimatorConfig("fused", 0.0), network.connect(), "t", period=0.1)
    follower = FollowerBrain(1, CODEC, network.connect(), symbols_key("t", 0), start, offset, PursuitConfig())
    return network, leader, follower


def test_the_follower_rebuilds_what_the_leader_estimates_to_within_the_codec():
    _, leader, follower = leader_and_follower()
    estimates = []
    for k in range(1, 301):  # a 30 s drive: speed up, turn, slow down
        t = k * 0.1
        accel = [0.3 * math.cos(0.2 * t), 0.2 * math.sin(0.3 * t)]
        leader.on_imu(t, accel, 0.1 * math.sin(0.1 * t))
        estimates.append(leader.estimator.position.copy())
        leader.tick()
        follower.receive()
    assert len(follower.leader_path) == 300
    gap = np.hypot(*(np.array(follower.leader_path) - np.array(estimates)).T)
    assert gap.max() < 0.05  # centimetres after 30 s: the error feedback at work
    assert follower.dropped == 0 and follower.missed == 0


def test_the_reference_is_anchored_at_the_followers_own_start():
    _, leader, follower = leader_and_follower(start=(5.0, -2.0, math.pi / 2), offset=(0.0, 0.0))
    for k in range(1, 21):
        leader.on_imu(k * 0.1, [1.0, 0.0], 0.0)  # straight ahead, along the leader's start heading
        leader.tick()
        follower.receive()
    ref = np.array(follower.reference)
    assert ref[0].tolist() == pytest.approx([5.0, -2.0])
    assert np.allclose(ref[:, 0], 5.0, atol=0.05)  # the follower faces +y, so "ahead" is +y for it
    assert ref[-1, 1] > -2.0 + 1.5


def test_malformed_forged_replayed_and_missing_messages_are_counted_not_fatal():
    network = LocalNetwork()
    key = b"swarm key"
    leader = LeaderBrain(0, CODEC, EstimatorConfig("fused", 0.0), network.connect(), "t", period=0.1, key=key)
    follower = FollowerBrain(
        1, CODEC, network.connect(), symbols_key("t", 0), (0, 0, 0), (0, 0), PursuitConfig(), key=key
    )
    rogue = network.connect()
    topic = symbols_key("t", 0)
    for k in range(1, 4):
        leader.on_imu(k * 0.1, [0.1, 0.0], 0.0)
        leader.tick()
    rogue.publish(topic, b"\x01garbage")
    old = SymbolMessage(0, 0, 1, 0.2, 0.1, CODEC.quantise(np.zeros((1, 2))))
    rogue.publish(topic, encode_symbols(old, CODEC, key))  # a replayed sequence number
    rogue.publish(topic, encode_symbols(replace(old, seq=50), CODEC, b"wrong key"))  # forged
    rogue.publish(topic, encode_symbols(replace(old, seq=51), CODEC))  # untagged
    assert follower.receive() == 3
    assert follower.dropped == 4
    assert dict(follower.inbox.dropped) == {"malformed": 1, "replayed": 1, "forged": 1, "unauthenticated": 1}
    leader.seq += 2  # two messages lost on the way
    leader.on_imu(0.4, [0.1, 0.0], 0.0)
    leader.tick()
    follower.receive()
    assert follower.missed == 2


@pytest.mark.parametrize("cut", [0, 5, 17, 18, 19])
def test_decode_rejects_truncated_payloads(cut):
    data = encode_symbols(SymbolMessage(3, 1, 7, 1.0, 0.1, CODEC.quantise(np.ones((3, 2)))), CODEC)
    frame = decode(data)
    assert decode_symbols(frame, CODEC).seq == 7
    with pytest.raises(ValueError):
        decode_symbols(replace(frame, payload=frame.payload[:cut]), CODEC)


def test_fused_estimator_calibrates_and_turns_samples_into_the_start_frame():
    est = LeaderEstimator(EstimatorConfig("fused", calibrate_s=1.0))
    bias = np.array([0.2, -0.1])
    for k in range(1, 11):  # at rest: only the bias
        assert est.push(k * 0.1, bias, 0.05).tolist() == [0.0, 0.0]
    assert est.accel_bias.tolist() == pytest.approx(bias.tolist())
    nav = est.push(1.1, bias + np.array([1.0, 0.0]), 0.05 + math.pi / 2 / 0.1)  # turned left 90° meanwhile
    assert nav.tolist() == pytest.approx([0.0, 1.0], abs=1e-9)
    with pytest.raises(ValueError, match="gyro"):
        LeaderEstimator(EstimatorConfig("fused", 0.0)).push(0.1, [0.0, 0.0])


def test_formations():
    circle = formation_offsets("circle", 4, spacing=2.0)
    assert np.allclose(np.hypot(*circle.T), 2.0)
    assert circle[0].tolist() == pytest.approx([-2.0, 0.0])  # the first one behind
    assert formation_offsets("custom", 1, custom=[[1.0, 2.0]]).tolist() == [[1.0, 2.0]]
    with pytest.raises(ValueError, match="custom formation needs 2"):
        formation_offsets("custom", 2, custom=[[1.0, 2.0]])
    with pytest.raises(ValueError, match="unknown formation"):
        formation_offsets("diamond", 3)


def test_pursuit_turns_in_place_or_loops_round_by_kinematics():
    behind = np.array([-2.0, 0.5])
    v, w = pursuit_command(np.zeros(3), behind, np.zeros(2), PursuitConfig())
    assert v == 0.0 and w > 0  # a diff-drive robot turns on the spot towards it
    car = PursuitConfig(max_speed=1.0, min_turning_radius=0.8)
    v, w = pursuit_command(np.zeros(3), behind, np.zeros(2), car)
    assert v > 0 and w / v == pytest.approx(1 / 0.8)  # a car loops round at full lock
    v, w = pursuit_command(np.zeros(3), np.array([0.02, 0.0]), np.zeros(2), PursuitConfig())
    assert (v, w) == (0.0, 0.0)  # at a standing slot: stop


class _Lossy:
    """A bus whose subscriptions lose the listed deliveries (by arrival index)."""

    def __init__(self, inner, lose):
        self.inner, self.lose = inner, set(lose)

    def subscribe(self, pattern):
        sub, lose, count = self.inner.subscribe(pattern), self.lose, [0]

        class Sub:
            def drain(self):
                out = []
                for m in sub.drain():
                    if count[0] not in lose:
                        out.append(m)
                    count[0] += 1
                return out

            def close(self):
                sub.close()

        return Sub()


def test_after_a_gap_a_keyframe_puts_the_follower_back_on_the_lossless_stream():
    network = LocalNetwork()
    leader = LeaderBrain(
        0, CODEC, EstimatorConfig("fused", 0.0), network.connect(), "t", period=0.1, keyframe_every=10
    )
    clean = FollowerBrain(
        1, CODEC, network.connect(), symbols_key("t", 0), (0, 0, 0), (0, 0), PursuitConfig()
    )
    lossy = FollowerBrain(
        2,
        CODEC,
        _Lossy(network.connect(), range(3, 7)),
        symbols_key("t", 0),
        (0, 0, 0),
        (0, 0),
        PursuitConfig(),
    )
    for k in range(1, 41):
        leader.on_imu(k * 0.1, [0.5 * math.sin(0.3 * k), 0.3], 0.0)
        leader.tick()
        clean.receive()
        lossy.receive()
    assert lossy.missed > 0 and lossy.reanchors == 1
    tail_clean = np.array(clean.leader_path)[-25:]
    tail_lossy = np.array(lossy.leader_path)[-25:]
    assert np.array_equal(tail_clean, tail_lossy)  # exactly back, not approximately


def test_a_leader_taking_over_mid_motion_opens_with_its_velocity():
    network = LocalNetwork()
    own = LeaderEstimator(EstimatorConfig("fused", 0.0))
    for k in range(1, 21):  # it has been driving: 2 s at 0.5 m/s², turning left at 0.2 rad/s
        own.push(k * 0.1, [0.5, 0.0], 0.2)
    heading = own.heading
    world_velocity = own.path.state()[2]
    leader = LeaderBrain(4, CODEC, own, network.connect(), "t", period=0.1, term=3)
    follower = FollowerBrain(
        1,
        CODEC,
        network.connect(),
        symbols_key("t", 4),
        (0, 0, 0),
        (0, 0),
        PursuitConfig(),
        await_keyframe=True,
    )
    leader.take_over()
    leader.tick()
    assert follower.receive() == 0 and follower.reanchors == 1
    c, s = math.cos(-heading), math.sin(-heading)
    expected = [c * world_velocity[0] - s * world_velocity[1], s * world_velocity[0] + c * world_velocity[1]]
    assert follower._stream.velocity.tolist() == pytest.approx(expected)  # in the new leader's body frame now
    speed = float(np.hypot(*world_velocity))
    assert speed > 0.9  # about 0.5 m/s² for 1.9 s (the first sample starts the clock)
    leader.on_imu(2.1, [0.0, 0.0], 0.0)
    leader.tick()
    assert follower.receive() == 1
    step = follower.leader_path[-1]
    assert np.hypot(*step) == pytest.approx(0.1 * speed, rel=0.05)  # it goes on at the speed it had
    assert step[0] > 0.9 * np.hypot(*step)  # and roughly straight ahead of where it took over


def test_a_host_seats_robots_that_start_together_in_one_flock_and_a_latecomer_in_its_own():
    network = LocalNetwork(lockstep=False)
    host = FlockHost(network.connect(), StarCodec())
    config = PursuitConfig()
    first = host.seat(1, "k/symbols", 3, (0.0, 0.0, 0.0), (-1.0, 0.0), config, await_keyframe=True)
    second = host.seat(2, "k/symbols", 3, (0.0, 1.0, 0.0), (-1.0, 1.0), config, await_keyframe=True)
    other_term = host.seat(3, "k/symbols", 4, (0.0, 2.0, 0.0), (-1.0, 2.0), config, await_keyframe=True)
    assert first.flock is second.flock and other_term.flock is not first.flock
    assert first.flock.robots == (1, 2) and (first.row, second.row) == (0, 1)
    assert second.command((0.0, 5.0, 0.0)) == (0.0, 0.0)  # no symbol yet: it stands still
    first.receive()  # the flock has drained: nobody joins it any more, even in this cycle
    late = host.seat(4, "k/symbols", 3, (0.0, 3.0, 0.0), (-1.0, 3.0), config, await_keyframe=True)
    assert late.flock is not first.flock
    host.next_cycle()
    again = host.seat(5, "k/symbols", 3, (0.0, 4.0, 0.0), (-1.0, 4.0), config, await_keyframe=True)
    assert again.flock is not late.flock  # a new cycle: a new flock
    first.close()
    assert first.flock.active.tolist() == [False, True]
    second.close()
    assert not first.flock.active.any()


def test_a_follower_keeps_its_slot_when_a_robot_in_another_slot_takes_over_the_stream():
    """Leadership is a role, not a place: a new leader streams from its own slot in the stream's
    coordinates, and a follower of it (told only that leader's slot) finds its own slot where it was."""
    network = LocalNetwork()
    slots = formation_offsets("wedge", 2, 1.5)  # robot 1 and robot 2's slots; the first leader's is 0
    start2 = (10.0 + slots[1][0], 5.0 + slots[1][1], 0.0)  # robot 2, in its slot, facing the way
    own = LeaderEstimator(EstimatorConfig("fused", 0.0))
    for k in range(1, 11):
        own.push(0.1 * k, [0.0, 0.0], 0.0)  # robot 1 at rest, its IMU running
    leader = LeaderBrain(1, CODEC, own, network.connect(), "t", period=0.1, term=2)
    follower = FollowerBrain(
        2, CODEC, network.connect(), symbols_key("t", 1), start2, slots[1], PursuitConfig(),
        await_keyframe=True, term=2, leader_slot=slots[0],
    )  # fmt: skip
    leader.take_over(slots[0], 0.0, (0.5, 0.0))  # at its slot, moving at 0.5 m/s along x
    leader.tick()
    follower.receive()
    assert follower.slot[0].tolist() == pytest.approx(start2[:2])  # its own slot, no jump
    assert follower.slot_velocity[0].tolist() == pytest.approx([0.5, 0.0], abs=1e-9)
    leader.on_imu(1.1, [0.0, 0.0], 0.0)
    leader.tick()
    follower.receive()
    assert follower.slot[0].tolist() == pytest.approx([start2[0] + 0.05, start2[1]], abs=1e-9)


def test_over_a_minute_the_rebuilt_path_stays_on_the_leaders_estimate():
    """The codec's error feedback holds the velocity within a quantum; the leader also steers the
    stream onto its estimate's path, so the position error does not walk off with time."""
    _, leader, follower = leader_and_follower()
    rng = np.random.default_rng(3)
    accel = np.zeros(2)
    estimates = []
    for k in range(1, 601):  # 60 s at 10 Hz of a slowly wandering acceleration
        accel = 0.95 * accel + rng.normal(0.0, 0.05, 2)
        leader.on_imu(0.1 * k, accel, 0.0)
        leader.tick()
        follower.receive()
        estimates.append(leader.estimator.path.position)
    gap = np.hypot(*(np.array(follower.leader_path) - np.array(estimates)).T)
    assert gap.max() < 0.01  # 5 mm measured; 25 mm without the steering, and growing


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_hosted_brains_estimate_as_brains_of_their_own_bit_for_bit(seed):
    """Brains whose estimators' filters are rows of their host's bank (readings staged, taken all at
    once) know where they are exactly as brains with banks of their own: through their odometry,
    their IMU samples and a handover, whoever reads in whatever order. A new leader's stream opens
    where it thought it was at its last IMU sample, kept when its estimate moved on."""
    rng = np.random.default_rng(seed)
    slots = ((0.0, 0.0), (-1.0, 1.0), (-1.0, -1.0), (-2.0, 0.0))
    configs = [
        AgentConfig(
            robot,
            0,
            "t",
            CODEC,
            EstimatorConfig("odometry", calibrate_s=0.2),
            PursuitConfig(),
            0.1,
            (*slots[robot], 0.0),
            slots,
        )
        for robot in range(len(slots))
    ]
    hosted_net, alone_net = LocalNetwork(), LocalNetwork()
    host = FlockHost(hosted_net.connect(), CODEC)
    hosted = [RobotAgent(c, hosted_net.connect(), host=host) for c in configs]
    alone = [RobotAgent(c, alone_net.connect()) for c in configs]
    poses = np.array([c.start_pose for c in configs])
    everyone = np.arange(len(slots))
    for k in range(1, 121):
        t = 0.01 * k
        host.next_cycle()
        for robot in rng.permutation(len(slots)).tolist():
            poses[robot] += rng.uniform(-0.005, 0.01, 3)
            body = rng.uniform(0.0, 0.5, 2)
            for agent in (hosted[robot], alone[robot]):
                agent.decide(t, 1.0, poses[robot], body)
            if rng.random() < 0.3:  # one brain reads its pose while others' readings are staged
                assert np.array_equal(hosted[robot].pose, alone[robot].pose)
        if k == 61:  # the odometry at robot 2's IMU sample (at the end of tick 60, as in a run)
            at_sample = hosted[2].stream_pose(alone[2].pose)
        if k == 65:  # robot 2 takes the lead: its stream's filter restarts from its pose then
            for agent in (hosted[2], alone[2]):
                agent.lead(1, t)
                assert np.array_equal(agent.estimator.position, at_sample[0])
                assert agent.estimator.heading == at_sample[1]
        have, own = host.own_poses(everyone)
        assert have.all()
        assert np.array_equal(own, np.array([agent.pose for agent in alone]))
        if k % 10 == 0:
            for robot in rng.permutation(len(slots)).tolist():
                accel, gyro = rng.normal(0, 0.3, 2), float(rng.normal(0, 0.2))
                for agent in (hosted[robot], alone[robot]):
                    agent.on_imu(t + 0.01, accel, gyro)  # it sampled as the world stepped
        for mine, its in zip(hosted, alone, strict=True):
            assert np.array_equal(mine.pose, its.pose)
            assert np.array_equal(mine.estimator.position, its.estimator.position)
            assert mine.estimator.heading == its.estimator.heading
            assert all(map(np.array_equal, mine.estimator.target(), its.estimator.target()))
    assert hosted[0].estimator._fusion is hosted[3].estimator._fusion is host.filters
    assert alone[0].estimator._fusion is not alone[3].estimator._fusion


def test_a_tick_of_hosted_brains_odometry_is_one_kernel_call(monkeypatch):
    """What hosting the filters is for: brains that each read their odometry (and keep their pose at
    an IMU sample) stage their readings, and the host's bank takes them all in one call."""
    calls = []
    push = fusion_kernels.push_readings
    monkeypatch.setattr(
        fusion_kernels, "push_readings", lambda s, rows, *a: calls.append(len(rows)) or push(s, rows, *a)
    )
    slots = tuple((-float(i), 0.0) for i in range(6))
    network = LocalNetwork()
    host = FlockHost(network.connect(), CODEC)
    estimator = EstimatorConfig("odometry", calibrate_s=0.0)
    agents = [
        RobotAgent(
            AgentConfig(i, 0, "t", CODEC, estimator, PursuitConfig(), 0.1, (*slots[i], 0.0), slots),
            network.connect(),
            host=host,
        )
        for i in range(len(slots))
    ]
    for k in range(1, 31):
        t = 0.01 * k
        for i, agent in enumerate(agents):
            agent.on_odometry(t, (slots[i][0] + 0.005 * k, 0.0, 0.0), (0.5, 0.0))
        have, _ = host.own_poses(np.arange(len(slots)))
        for i, agent in enumerate(agents):
            if (k + i) % 10 == 0:  # their IMUs sample at 10 Hz, out of step
                agent.on_imu(t + 0.01, (0.0, 0.0), 0.0)
    assert have.all()
    assert calls == [2 * len(slots)] * 29  # one call a tick (the first reading starts the rows)


def test_a_brain_alone_takes_its_odometry_at_once(monkeypatch):
    """A brain with a bank of its own has no one to wait for: each reading is one call, none staged."""
    calls = []
    push = fusion_kernels.push_readings
    monkeypatch.setattr(
        fusion_kernels, "push_readings", lambda s, rows, *a: calls.append(len(rows)) or push(s, rows, *a)
    )
    slots = ((0.0, 0.0), (-1.0, 0.0))
    estimator = EstimatorConfig("odometry", calibrate_s=0.0)
    agent = RobotAgent(
        AgentConfig(1, 0, "t", CODEC, estimator, PursuitConfig(), 0.1, (*slots[1], 0.0), slots),
        LocalNetwork().connect(),
    )
    for k in range(1, 6):
        agent.on_odometry(0.01 * k, (-1.0 + 0.005 * k, 0.0, 0.0), (0.5, 0.0))
        assert calls == [2] * (k - 1)  # at once (the first reading starts the rows)
        assert not np.isfinite(agent.estimator._fusion._staged_t).any()
