"""The election, tested as etcd tests raft: safety over many randomised runs, then one scenario per rule.

Every scenario runs on a :class:`swarm.experiments.stress.Cluster` (electors on an
in-process network behind faulty buses, ticked at 100 Hz), is deterministic in
its seed, and also checks that no term had two leaders.
"""

import json
import math
import struct

import numpy as np
import pytest

from agents.eightstar import StarCodec
from agents.election import (
    ANSWER,
    EVENT_KINDS,
    HEARTBEAT,
    LEADER,
    ElectionConfig,
    ElectionEvent,
    ElectionHost,
    Elector,
    election_key,
)
from agents.hosting import FlockHost
from agents.role import HandoverPolicy, Role
from comms import keys
from comms.bus import LocalNetwork
from comms.faults import FaultSpec, Partition
from comms.wire import Frame, Kind, RunKey, encode
from swarm.experiments.stress import Cluster, cli, leaders_by_term, run_once, stress, violations

CONFIG = ElectionConfig()
LO, HI = CONFIG.election_timeout
# Robot 0 is by far the best placed: it times out first and everyone accepts it.
FAVOURITE = [1.0, 0.1, 0.1, 0.1, 0.1]


def elect(cluster, until=3.0):
    """Run until ``until``; return the leader, after checking that everyone follows it."""
    cluster.run(until)
    leader = cluster.leader()
    assert leader is not None
    for robot in cluster.alive - cluster.stalled:
        assert cluster.electors[robot].leader == leader
        assert cluster.electors[robot].term == cluster.electors[leader].term
    return leader


def until_leader(cluster, limit):
    """Step until some robot takes office (returns when) or ``limit`` passes (returns ``inf``)."""
    while cluster.next_t < limit:
        if any(e.kind == "leader" for e in cluster.step()):
            return cluster.t
    return math.inf


def safe(cluster):
    assert violations(cluster.events) == []
    return True


# -- safety over many randomised runs ----------------------------------------------------------


def test_at_most_one_leader_per_term_over_many_randomised_runs():
    report = stress(30, seed=3, duration=12.0)
    assert report.violations == 0, report.format()
    assert report.leader_crashes >= 30
    assert report.elections >= 2 * report.runs
    assert report.median < 1.0


def test_the_safety_check_catches_an_unsafe_election():
    # Without a quorum both sides of a partition elect: the check must see it.
    report = stress(10, seed=3, duration=12.0, config=ElectionConfig(quorum=False))
    assert report.violations > 0
    assert "two leaders" in report.format()


def test_runs_are_deterministic_per_seed():
    assert run_once(5, 2, duration=8.0) == run_once(5, 2, duration=8.0)
    spec = FaultSpec(loss=0.2, delay=0.02)
    assert Cluster(5, 9, spec=spec).run(4.0) == Cluster(5, 9, spec=spec).run(4.0)


# -- crashes and partitions ------------------------------------------------------------------------


@pytest.mark.parametrize("fast_failover", [True, False])
def test_a_new_leader_soon_after_the_leader_crashes(fast_failover):
    config = ElectionConfig(fast_failover=fast_failover)
    bound = (HI - LO) if fast_failover else HI  # the timeout still to run, then one round trip
    for seed in range(8):
        cluster = Cluster(5, seed, config, scores=list(np.random.default_rng(seed).uniform(0, 1, 5)))
        old = elect(cluster)
        crashed_at = cluster.next_t
        cluster.crash(old)
        assert until_leader(cluster, 10.0) - crashed_at <= bound + 0.05
        assert elect(cluster, cluster.t + 0.2) != old
        assert safe(cluster)


def test_a_new_leader_after_a_crash_despite_loss_and_delay():
    spec = FaultSpec(loss=0.1, delay=0.02, jitter=0.01, duplicate=0.05, reorder=0.05)
    for seed in range(8):
        cluster = Cluster(5, seed, spec=spec, scores=list(np.random.default_rng(seed).uniform(0, 1, 5)))
        cluster.run(3.0)
        crashed_at = cluster.next_t
        cluster.crash(cluster.leader())
        assert until_leader(cluster, 10.0) - crashed_at < 3.0
        assert safe(cluster)


def test_an_old_leader_that_rejoins_after_a_partition_steps_down():
    spec = FaultSpec(partitions=(Partition(3.0, 6.0, ((0,),)),))
    cluster = Cluster(5, 1, spec=spec, scores=FAVOURITE)
    assert elect(cluster) == 0
    old_term = cluster.electors[0].term
    cluster.run(6.0)
    # The majority elected someone in a later term; the cut-off leader still thinks it leads.
    new = max((e for e in cluster.events if e.kind == "leader"), key=lambda e: e.term)
    assert new.robot != 0 and new.term > old_term
    assert cluster.electors[0].role == LEADER and cluster.electors[0].term == old_term
    assert elect(cluster, 6.5) == new.robot
    assert cluster.electors[0].role == "follower"
    steps = [e.details["reason"] for e in cluster.events if e.robot == 0 and e.kind == "step_down"]
    assert steps == ["higher term"]
    assert safe(cluster)


def test_a_minority_never_elects_with_quorum_on():
    spec = FaultSpec(partitions=(Partition(0.0, math.inf, ((0, 1),)),))
    cluster = Cluster(5, 2, spec=spec, scores=[1.0, 1.0, 0.1, 0.1, 0.1])
    cluster.run(10.0)
    assert {e.robot for e in cluster.events if e.kind == "leader"} <= {2, 3, 4}
    assert cluster.leader() in {2, 3, 4}
    assert safe(cluster)


def test_crashed_robots_stay_in_the_quorum():
    # A quorum that shrank with the membership let a partitioned minority elect a second leader in a
    # term whose voters had crashed since (the stress test found this run); the roster never shrinks.
    assert run_once(2, 545, max_down=3).violations == ()
    cluster = Cluster(5, 3, scores=FAVOURITE)
    assert elect(cluster) == 0
    for robot in (0, 1, 2):
        cluster.crash(robot)
    cluster.run(8.0)
    assert cluster.leader() is None  # two of five cannot elect, whatever presence says
    assert all(cluster.electors[r].roster == set(range(5)) for r in (3, 4))
    cluster.restart(1, keep=True)
    assert until_leader(cluster, 10.0) < 10.0
    assert safe(cluster)


def test_a_candidate_that_knows_too_few_robots_is_refused_until_it_learns_them():
    network = LocalNetwork()
    electors = [Elector(r, network.connect(), "s", CONFIG, np.random.default_rng(r)) for r in range(3)]
    views = [{0, 1}, {0, 1, 2}, {0, 1, 2}]  # robot 0 has not heard of robot 2 yet
    scores = [1.0, 0.1, 0.1]  # so that robot 0 campaigns first
    events = []
    for step in range(200):
        for r in (0, 1):  # robot 2 is silent: without it, 0 and 1 make a majority only of {0, 1}
            events += electors[r].tick(step / 100, views[r], scores[r])
        network.settle()
    assert any(e.kind == "prevote_rejected" and e.details["why"] == "roster" for e in events)
    assert electors[0].roster == {0, 1, 2}  # it learnt robot 2 from the refusal
    assert electors[0].role == LEADER and [e.details["roster"] for e in events if e.kind == "leader"] == [3]


def test_no_one_leads_when_no_side_has_a_majority():
    spec = FaultSpec(partitions=(Partition(0.0, math.inf, ((0, 1), (2, 3))),))
    cluster = Cluster(5, 2, spec=spec)
    cluster.run(10.0)
    assert not [e for e in cluster.events if e.kind == "leader"]
    # PreVote keeps the terms where they were: nobody could have won.
    assert all(e.term == 0 for e in cluster.electors.values())


def test_without_quorum_a_robot_that_hears_nobody_leads_alone():
    spec = FaultSpec(partitions=(Partition(0.0, math.inf, ((0,),)),))
    cluster = Cluster(5, 2, ElectionConfig(quorum=False), spec)
    cluster.run(5.0)
    leading = {r for r, e in cluster.electors.items() if e.role == LEADER}
    assert 0 in leading and len(leading) == 2
    assert elect(Cluster(1, 0), 2.0) == 0  # a swarm of one is its own majority, quorum or not


def test_split_votes_resolve():
    # No PreVote, equal scores, timeouts within 100 ms of each other and a 100 ms delay: robots
    # campaign before they hear each other, so elections split, until the random draws separate them.
    config = ElectionConfig(prevote=False, score_weight=0.0, election_timeout=(0.5, 0.6))
    for seed in range(6):
        cluster = Cluster(5, seed, config, FaultSpec(delay=0.1))
        cluster.run(10.0)
        won = leaders_by_term(cluster.events)
        campaigns = {}
        for e in cluster.events:
            if e.kind == "term" and e.details["reason"] == "campaign":
                campaigns.setdefault(e.term, set()).add(e.robot)
        assert any(len(rs) > 1 and term not in won for term, rs in campaigns.items())  # it did split
        elect(cluster, 10.0)  # and it resolved
        assert safe(cluster)


# -- leadership transfer ---------------------------------------------------------------------------


def test_transfer_to_a_live_successor_hands_over_at_once():
    cluster = Cluster(5, 3, scores=FAVOURITE)
    assert elect(cluster) == 0
    term = cluster.electors[0].term
    events = cluster.transfer(3, "battery low")
    assert [(e.kind, e.details) for e in events] == [("transfer", {"successor": 3, "reason": "battery low"})]
    assert elect(cluster, cluster.t + 0.1) == 3  # one round trip, no timeout
    assert cluster.electors[3].term == term + 1
    assert not [e for e in cluster.events if e.kind == "transfer_failed"]
    cluster.run(cluster.t + 2.0)
    assert cluster.leader() == 3  # robot 0 scores better, but a follower hearing its leader stays put
    assert safe(cluster)


def test_transfer_to_a_dead_successor_times_out_and_a_normal_election_follows():
    cluster = Cluster(5, 4, scores=FAVOURITE)
    assert elect(cluster) == 0
    cluster.crash(3)
    asked = cluster.t
    cluster.transfer(3, "rotation")
    cluster.run(asked + CONFIG.transfer_timeout + 0.02)
    failed = [e for e in cluster.events if e.kind == "transfer_failed"]
    assert len(failed) == 1 and failed[0].t == pytest.approx(asked + CONFIG.transfer_timeout, abs=0.011)
    assert cluster.electors[0].role == "follower"
    assert until_leader(cluster, asked + 3.0) < asked + CONFIG.transfer_timeout + HI + 0.1
    assert elect(cluster, cluster.t + 0.1) not in (0, 3)
    assert safe(cluster)


def test_a_slow_successor_does_not_disrupt_when_it_wakes_up():
    cluster = Cluster(5, 5, scores=FAVOURITE)
    assert elect(cluster) == 0
    cluster.stalled.add(2)  # alive and a member, but not ticking
    cluster.transfer(2, "rotation")
    cluster.run(cluster.t + 2.5)
    leader = cluster.leader()
    assert leader not in (None, 0, 2)
    term = cluster.electors[leader].term
    cluster.stalled.clear()  # it now reads the stale TRANSFER, among everything else
    cluster.run(cluster.t + 2.0)
    assert elect(cluster, cluster.t) == leader and cluster.electors[leader].term == term
    assert safe(cluster)


def test_step_down_hands_over_to_another_robot():
    cluster = Cluster(5, 6, scores=FAVOURITE)
    assert elect(cluster) == 0
    events = cluster.electors[0].step_down(cluster.t, "docking")
    assert [e.kind for e in events] == ["step_down"]
    assert cluster.electors[0].step_down(cluster.t, "again") == []
    assert elect(cluster, cluster.t + HI + 0.2) != 0
    with pytest.raises(RuntimeError):
        cluster.electors[0].transfer(cluster.t, 1, "not the leader")
    assert safe(cluster)


# -- PreVote ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("prevote", [True, False])
def test_an_isolated_robot_cannot_disturb_the_leader_with_prevote(prevote):
    spec = FaultSpec(partitions=(Partition(3.0, 8.0, ((4,),)),))
    cluster = Cluster(5, 7, ElectionConfig(prevote=prevote), spec, scores=FAVOURITE)
    assert elect(cluster) == 0
    term = cluster.electors[0].term
    cluster.run(8.0)
    isolated_term = cluster.electors[4].term
    cluster.run(10.0)
    if prevote:
        assert isolated_term == term  # it asked, nobody answered, it never raised its term
        assert elect(cluster, 10.0) == 0 and cluster.electors[0].term == term
        assert not [e for e in cluster.events if e.kind == "step_down"]
    else:
        assert isolated_term > term + 3  # without PreVote every timeout raised it
        # ... and on its return it deposed the leader.
        assert any(e.robot == 0 and e.kind == "step_down" for e in cluster.events)
    assert safe(cluster)


def test_the_best_placed_robot_usually_wins_the_first_election():
    scores = [0.3, 0.5, 0.9, 0.4, 0.6]
    wins = 0
    for seed in range(20):
        cluster = Cluster(5, seed, scores=scores)
        until_leader(cluster, 5.0)
        wins += cluster.leader() == 2
    assert wins >= 16  # a uniform choice would give 4


def test_a_voter_refuses_a_much_worse_candidate():
    # Timeouts ignore the score here, so robot 0 often times out first; both others are better placed.
    config = ElectionConfig(score_weight=0.0)
    refused = 0
    for seed in range(30):
        cluster = Cluster(3, seed, config, scores=[0.0, 0.9, 0.9])
        cluster.run(3.0)
        assert cluster.leader() in (1, 2)
        assert 0 not in {e.robot for e in cluster.events if e.kind == "leader"}
        refused += any(e.kind == "prevote_rejected" and e.details["why"] == "score" for e in cluster.events)
    assert refused >= 5


# -- restarts --------------------------------------------------------------------------------------


def test_a_robot_that_restarts_keeps_its_term_or_stays_quiet():
    cluster = Cluster(5, 8, scores=FAVOURITE)
    assert elect(cluster) == 0
    term = cluster.electors[3].term
    cluster.crash(3)
    cluster.crash(4)
    cluster.run(4.0)
    cluster.restart(3, keep=True)
    assert cluster.electors[3].saved == (term, 0)  # it had voted for robot 0
    assert cluster.electors[3].roster == set(range(5))
    cluster.restart(4, keep=False)
    back = cluster.t
    cluster.run(back + 2 * HI)
    assert not [e for e in cluster.events if e.robot == 4 and e.t > back and e.kind in ("vote", "prevote")]
    assert elect(cluster, cluster.t + 0.2) == 0 and cluster.electors[4].term == term


# -- the wire --------------------------------------------------------------------------------------


def test_forged_unauthenticated_and_malformed_frames_are_dropped():
    cluster = Cluster(3, 1, key=b"swarm key", scores=[1.0, 0.1, 0.1])
    assert elect(cluster, 2.0) == 0
    intruder = cluster.network.connect()
    key = election_key("stress", 7)
    t = cluster.t
    intruder.publish(key, encode(Frame(Kind.HEARTBEAT, 99, 7, 10**6, t, HEARTBEAT.pack(1.0))))
    intruder.publish(key, encode(Frame(Kind.HEARTBEAT, 99, 7, 10**6, t, HEARTBEAT.pack(1.0)), b"wrong"))
    intruder.publish(key, encode(Frame(Kind.HEARTBEAT, 99, 7, 10**6, t, b"xx"), b"swarm key"))
    intruder.publish(key, b"garbage")
    cluster.run(cluster.t + 0.5)
    assert elect(cluster, cluster.t) == 0 and cluster.electors[0].term == 1
    dropped = cluster.electors[1].inbox.dropped
    assert dropped["unauthenticated"] == 1 and dropped["forged"] == 1
    assert dropped["malformed"] == 1 and dropped["bad_payload"] == 1


def test_presence_for_robots_outside_the_roster_is_ignored_and_counted_with_a_key():
    # Presence is anyone's to declare: with a key, ten made-up robots must neither join the roster
    # (no majority of 13 with three alive) nor stop the three from electing after their leader dies.
    network, key, rng = LocalNetwork(), RunKey(b"swarm key", 1), np.random.default_rng(4)
    roster = frozenset({0, 1, 2})
    electors = {
        r: Elector(r, network.connect(), "s", CONFIG, rng.spawn(1)[0], key, roster=roster) for r in roster
    }
    alive, fake, events = set(roster), frozenset(range(3, 13)), []

    def run(until, t=0.0):
        while t < until:
            members = frozenset(alive) | fake
            for r in sorted(alive):
                events.extend(electors[r].tick(t, members, [1.0, 0.5, 0.2][r]))
            network.settle()
            t = round(t + 0.01, 2)
        return t

    t = run(2.0)
    assert [e.robot for e in events if e.kind == "leader"] == [0]
    electors[0].close()
    alive.discard(0)
    run(4.0, t)
    new = [e for e in events if e.kind == "leader" and e.robot != 0]
    assert new and new[0].t < t + (HI - LO) + 0.1  # fast failover, as if the tokens were not there
    assert violations(events) == []
    for r in (1, 2):
        assert electors[r].roster == roster
        assert electors[r].inbox.dropped["unknown_presence"] == 10  # counted once each, not every tick
    # Without a key a token is worth a frame: presence joins the roster (and costs availability).
    open_elector = Elector(5, network.connect(), "s", CONFIG, rng, None, roster=roster)
    open_elector.tick(0.0, frozenset({0, 1, 2, 9}), 0.5)
    assert open_elector.roster == {0, 1, 2, 5, 9}


def test_events_are_json_lines_with_the_fields_the_log_needs():
    cluster = Cluster(5, 2, spec=FaultSpec(loss=0.2))
    cluster.run(3.0)
    cluster.crash(cluster.leader())
    cluster.run(5.0)
    kinds = {e.kind for e in cluster.events}
    assert {"term", "prevote", "vote", "leader"} <= kinds <= EVENT_KINDS
    for event in cluster.events:
        line = json.loads(json.dumps(event.as_dict()))
        assert {"t", "kind", "term", "robot"} <= line.keys()
    with pytest.raises(ValueError, match="kind"):
        ElectionEvent(0.0, "coronation", 1, 0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"heartbeat": 0.0},
        {"election_timeout": (0.05, 1.0)},  # below the heartbeat period
        {"election_timeout": (1.0, 0.5)},
        {"election_timeout": 0.5},
        {"transfer_timeout": -1.0},
        {"score_margin": -0.1},
        {"score_weight": 1.5},
        {"quorum": "yes"},
    ],
)
def test_bad_configs_are_refused(kwargs):
    with pytest.raises(ValueError, match="ElectionConfig"):
        ElectionConfig(**kwargs)


def test_an_elector_checks_what_it_is_given():
    bus = LocalNetwork().connect()
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="rng"):
        Elector(0, bus, "s", CONFIG, None)
    with pytest.raises(ValueError, match="robot"):
        Elector(-1, bus, "s", CONFIG, rng)
    elector = Elector(0, bus, "s", CONFIG, rng)
    with pytest.raises(ValueError, match="score"):
        elector.tick(0.0, {0}, 1.5)
    with pytest.raises(ValueError, match="score"):
        elector.tick(0.0, {0}, math.nan)


def test_stress_report_and_cli(capsys):
    report = stress(2, seed=1, duration=8.0)
    text = report.format()
    assert "0 terms with two leaders" in text and "heartbeats" in text
    assert report.p99 >= report.median > 0
    assert cli(["--runs", "2", "--seed", "1", "--duration", "8"]) == 0
    assert "re-election" in capsys.readouterr().out


# -- electors hosted together ------------------------------------------------------------------


def _electors(
    hosted: bool, n: int = 5, seed: int = 4
) -> tuple[LocalNetwork, list[Elector], ElectionHost | None]:
    """``n`` electors on one in-process network: each on its own bus, or all on one host's."""
    network = LocalNetwork(lockstep=True)
    host = ElectionHost(network.connect(), "h", None) if hosted else None
    rngs = np.random.default_rng(seed).spawn(n)
    electors = [
        Elector(i, network.connect(), "h", CONFIG, rngs[i], roster=range(n), host=host) for i in range(n)
    ]
    return network, electors, host


def _run_electors(hosted: bool, scores: list[float]) -> tuple[list[dict], int]:
    """Electors ticked for 8 s; the leader crashes at 3 s. Hosted ones are ticked only when due.

    Returns every event and how many elector ticks there were.
    """
    network, electors, host = _electors(hosted)
    members = frozenset(range(len(electors)))
    events, ticks, crashed = [], 0, None
    for k in range(800):
        t = k * 0.01
        if k == 300:
            crashed = next(e.robot for e in electors if e.role == LEADER)
            electors[crashed].close()
            members = members - {crashed}
        if host is not None:
            host.collect()
            due = host.due(t, len(electors))
        for e in electors:
            if e.robot == crashed or (host is not None and not due[e.robot] and k != 300):
                continue  # the membership changed at 300: everyone looks
            ticks += 1
            events += [event.as_dict() for event in e.tick(t, members, scores[e.robot])]
        network.settle()
    return events, ticks


def test_hosted_electors_woken_by_their_deadlines_elect_as_electors_ticked_every_cycle():
    """One decoded copy of each frame and a tick only when due: the same terms, votes, leaders, times."""
    scores = [0.9, 0.5, 0.6, 0.5, 0.7]
    alone, every_tick = _run_electors(False, scores)
    hosted, woken = _run_electors(True, scores)
    assert hosted == alone
    assert [e["kind"] for e in alone].count("leader") == 2  # elected, then again after the crash
    assert woken < 0.3 * every_tick  # the leader every cycle; a follower about once per heartbeat


def test_an_elector_host_hands_a_broadcast_to_all_but_its_sender_and_an_answer_to_its_target():
    network, _, host = _electors(True, n=3)
    outsider = network.connect()  # a robot hosted elsewhere, answering robot 1
    frame = Frame(Kind.VOTE, 1, 7, 1, 0.0, ANSWER.pack(1, 1, 1) + struct.pack(">HHHHH", 4, 0, 1, 2, 7))
    outsider.publish(election_key("h", 7) + "/1", encode(frame))
    heartbeat = Frame(Kind.HEARTBEAT, 1, 0, 2, 0.0, HEARTBEAT.pack(0.5) + struct.pack(">HHHH", 3, 0, 1, 2))
    network.connect().publish(election_key("h", 0), encode(heartbeat))
    network.settle()
    host.collect()
    assert [f.kind for f in host.mail(1)] == [Kind.VOTE, Kind.HEARTBEAT]
    assert [f.kind for f in host.mail(2)] == [Kind.HEARTBEAT]
    assert host.mail(0) == []  # its own heartbeat
    assert host.inbox.dropped == {}


# -- followers that sleep through their leader's heartbeats ------------------------------------


def counted_mail(host: ElectionHost) -> dict[int, int]:
    """Watch ``host``'s mail: the dict it returns holds, by robot, how many frames each robot's
    elector found at its last look (a hosted elector that ticks as a follower must have had some,
    or a deadline or news of presence)."""
    mail: dict[int, int] = {}
    look = host.mail

    def counted(robot: int) -> list:
        frames = look(robot)
        mail[robot] = len(frames)
        return frames

    host.mail = counted
    return mail


def _run_roles(
    hosted: bool, hang: bool, n: int = 5, seed: int = 7
) -> tuple[list[dict], dict[int, list[float]]]:
    """``n`` robots' roles for 8 s, batteries draining at rates of their own; the leader crashes at 3 s
    (its presence goes) or, with ``hang``, falls silent (its presence stays: only the followers'
    timers, drawn at its last heartbeat, tell).

    Each robot announces its presence on its own bus. Hosted, the roles' electors share a
    :class:`FlockHost` that takes the heartbeats that only renew a follower's lease, and a role
    ticks only in the cycles the host says it is due; otherwise every role ticks every cycle on a
    connection of its own. A hosted elector that ticks as a follower must have had frames in its
    mail, a deadline passed or news of presence: anything else fails here.

    Returns every event, and when each robot's elector ticked as a follower.
    """
    network = LocalNetwork(lockstep=True)
    host = FlockHost(network.connect(), StarCodec(), swarm="h", idle_heartbeats=True) if hosted else None
    buses = [network.connect() for _ in range(n)]
    for i, bus in enumerate(buses):
        bus.announce(keys.presence("h", i))  # its presence lasts as long as its connection
    rngs = np.random.default_rng(seed).spawn(n)
    policy = HandoverPolicy(election=CONFIG)
    elections = None if host is None else host.elections
    roles = [
        Role(i, buses[i], "h", policy, rngs[i], None, range(n), 0, (0.0, 0.0), host=elections)
        for i in range(n)
    ]
    network.settle()
    drain = np.linspace(0.02, 0.04, n)  # the scores fall at rates of their own: the timers follow them
    events, follower_ticks, alive, presence_news = [], {i: [] for i in range(n)}, set(range(n)), False

    mail = counted_mail(elections) if elections is not None else {}

    def watched(role: Role):
        elector, tick = role.elector, role.elector.tick

        def checked(t, members, score):
            follower, wake = elector.role != LEADER, elector.next_wake
            events = tick(t, members, score)
            if follower:
                follower_ticks[elector.robot].append(t)
                if elections is not None:
                    woken = mail[elector.robot] or t >= wake or presence_news
                    assert woken, f"robot {elector.robot} ticked at {t} with nothing to do"
            return events

        elector.tick = checked

    for role in roles:
        watched(role)
    for k in range(800):
        t = k * 0.01
        presence_news = False
        if k == 300:  # the leader crashes (its elector, its connection and its presence go) or hangs
            crashed = next(role.robot for role in roles if role.elector.role == LEADER)
            alive.discard(crashed)
            if not hang:
                roles[crashed].close()
                buses[crashed].close()
                presence_news = True
                network.settle()
        battery = 1.0 - drain * t
        if host is not None:
            host.next_cycle()
            due = host.due(t, n, battery)
        for role in roles:
            if role.robot in alive and (host is None or due[role.robot]):
                events += [e.as_dict() for e in role.tick(t, float(battery[role.robot]), (0.0, 0.0))]
        network.settle()
    return events, follower_ticks


@pytest.mark.parametrize("hang", [False, True])
def test_hosted_followers_sleep_through_heartbeats_and_elect_as_roles_ticked_every_cycle(hang):
    """A heartbeat that only renews a follower's lease is taken by the host: the follower's elector is
    not ticked for it, yet every term, vote, leader and time is as with every role ticked every cycle
    (its lease, its timer and its generator's draws replayed from the heartbeats, scored from its
    battery as it was at each)."""
    alone, _ = _run_roles(False, hang)
    hosted, ticks = _run_roles(True, hang)
    assert hosted == alone
    assert [e["kind"] for e in alone].count("leader") == 2  # elected, then again after the crash
    # Between the first election and the crash, and after the second, the followers sleep.
    leaders = [e["robot"] for e in alone if e["kind"] == "leader"]
    for robot, times in ticks.items():
        if robot not in leaders:
            assert not [t for t in times if 1.5 <= t < 3.0 or t >= 5.0], (robot, times)
