"""Fault injection at the bus layer: each fault does what it says, at the rate it says, reproducibly."""

import itertools
import math
import statistics

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from comms.bus import BusClosedError, LocalNetwork, Message
from comms.faults import FaultSpec, FaultStats, FaultyBus, GilbertElliott, Partition, robot_from_key

PATTERN = "swarm/t/robot/*/x"


def key(robot):
    return f"swarm/t/robot/{robot}/x"


class Clock:
    """The simulation's time, advanced by the test."""

    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


class Rig:
    """One receiving robot (wrapped, plus a raw subscription on the same bus) and a sender."""

    def __init__(self, spec, seed=1, robot=9):
        self.clock = Clock()
        self.network = LocalNetwork()
        inner = self.network.connect()
        self.raw = inner.subscribe(PATTERN)
        self.bus = FaultyBus(inner, robot, spec, seed, self.clock, robot_from_key)
        self.sub = self.bus.subscribe(PATTERN)
        self.sender = self.network.connect()

    def send(self, n, robot=0):
        for i in range(n):
            self.sender.publish(key(robot), i.to_bytes(4, "big"))


def seqs(messages):
    return [int.from_bytes(m.payload, "big") for m in messages]


# ---------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: FaultSpec(loss=1.5), r"FaultSpec.loss must be a probability"),
        (lambda: FaultSpec(duplicate=-0.1), r"FaultSpec.duplicate must be a probability"),
        (lambda: FaultSpec(reorder=math.nan), r"FaultSpec.reorder must be a number"),
        (lambda: FaultSpec(loss=True), r"FaultSpec.loss must be a number"),
        (lambda: FaultSpec(delay=-1.0), r"FaultSpec.delay must be >= 0"),
        (lambda: FaultSpec(delay=math.inf), r"FaultSpec.delay must be finite"),
        (lambda: FaultSpec(delay=0.1, jitter=0.2), r"jitter must not exceed delay"),
        (lambda: FaultSpec(burst=0.3), r"burst must be a GilbertElliott"),
        (lambda: FaultSpec(partitions=Partition(0, 1, ((0,),))), r"tuple of Partition"),
        (lambda: FaultSpec(partitions=((0, 1, ((0,),)),)), r"must hold Partition objects"),
        (lambda: GilbertElliott(0.1, 1.2), r"GilbertElliott.p_bad_to_good must be a probability"),
        (lambda: GilbertElliott(0.1, 0.2, loss_in_bad=-1), r"GilbertElliott.loss_in_bad"),
        (lambda: Partition(-1.0, 2.0, ((0,),)), r"Partition.start must be >= 0"),
        (lambda: Partition(2.0, 2.0, ((0,),)), r"Partition.end must be after start"),
        (lambda: Partition(0.0, 1.0, ()), r"at least one group"),
        (lambda: Partition(0.0, 1.0, ((0,), ())), r"no empty group"),
        (lambda: Partition(0.0, 1.0, ((0, 1), (1, 2))), r"disjoint: robot 1 is listed twice"),
        (lambda: Partition(0.0, 1.0, (0, 1)), r"each partition group must be a tuple"),
        (lambda: Partition(0.0, 1.0, ((0, -1),)), r"robot ids"),
        (lambda: Partition(0.0, 1.0, ((0, 1.5),)), r"robot ids"),
        (lambda: FaultStats(delivered=-1), r"FaultStats.delivered"),
    ],
)
def test_bad_fields_are_refused_with_a_clear_message(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_lists_are_stored_as_tuples_and_an_endless_partition_is_allowed():
    p = Partition(5, math.inf, [[0, 1], [2]])
    assert p.groups == ((0, 1), (2,))
    spec = FaultSpec(partitions=[p])
    assert spec.partitions == (p,)
    assert hash(spec) == hash(FaultSpec(partitions=(Partition(5, math.inf, ((0, 1), (2,))),)))
    assert FaultSpec.none() == FaultSpec()


def test_the_bus_refuses_a_bad_seed_or_spec():
    inner = LocalNetwork().connect()
    with pytest.raises(ValueError, match="seed must be an int"):
        FaultyBus(inner, 0, FaultSpec(), 1.5, Clock(), robot_from_key)
    with pytest.raises(ValueError, match="spec must be a FaultSpec"):
        FaultyBus(inner, 0, {"loss": 0.1}, 1, Clock(), robot_from_key)


# ---------------------------------------------------------------- pass-through


def test_no_faults_delivers_exactly_what_the_inner_bus_does():
    rig = Rig(FaultSpec.none())
    others = [rig.network.connect() for _ in range(3)]
    for tick in range(20):
        rig.clock.t = tick * 0.1
        for i, bus in enumerate(others):
            for j in range(tick % 4):
                bus.publish(key(i), bytes([tick, j]))
        assert rig.sub.drain() == rig.raw.drain()
    stats = rig.bus.stats
    assert stats == FaultStats(delivered=sum(3 * (t % 4) for t in range(20)))
    assert rig.sub.pending == 0


def test_publishing_is_not_faulted_and_closing_closes_the_inner_bus():
    network = LocalNetwork()
    listener = network.connect().subscribe(PATTERN)
    bus = FaultyBus(network.connect(), 0, FaultSpec(loss=1.0), 1, Clock(), robot_from_key)
    own = bus.subscribe(PATTERN)
    bus.publish(key(0), b"hi")
    assert listener.drain() == [Message(key(0), b"hi")]
    assert own.drain() == []  # loss=1 applies to what this robot receives, its own echo included
    bus.close()
    bus.close()
    assert own.drain() == []
    with pytest.raises(BusClosedError):
        bus.publish(key(0), b"x")


def test_other_attributes_of_the_inner_bus_pass_through():
    class WithPresence:
        def __init__(self):
            self.announced = []

        def announce(self, name):
            self.announced.append(name)

    inner = WithPresence()
    bus = FaultyBus(inner, 0, FaultSpec(), 1, Clock(), robot_from_key)
    bus.announce("robot/0")
    assert inner.announced == ["robot/0"]
    with pytest.raises(AttributeError):
        bus.watch  # noqa: B018 - the inner bus has no such thing


# ---------------------------------------------------------------- loss


def test_bernoulli_loss_rate_over_ten_thousand_messages():
    n, p = 10_000, 0.2
    rig = Rig(FaultSpec(loss=p))
    rig.send(n)
    delivered = rig.sub.drain()
    stats = rig.sub.stats
    assert stats.delivered == len(delivered) and stats.delivered + stats.dropped_loss == n
    assert abs(stats.dropped_loss / n - p) < 4 * math.sqrt(p * (1 - p) / n)
    assert seqs(delivered) == sorted(seqs(delivered))


def loss_runs(lost):
    """Lengths of the runs of consecutive lost messages."""
    runs, current = [], 0
    for gone in lost:
        if gone:
            current += 1
        elif current:
            runs.append(current)
            current = 0
    return runs + ([current] if current else [])


def lost_flags(spec, n, seed=1):
    rig = Rig(spec, seed=seed)
    rig.send(n)
    kept = set(seqs(rig.sub.drain()))
    return [i not in kept for i in range(n)]


def test_gilbert_elliott_loses_in_bursts_of_the_right_length_at_the_right_rate():
    n = 20_000
    ge = GilbertElliott(p_good_to_bad=0.05, p_bad_to_good=0.25)
    lost = lost_flags(FaultSpec(burst=ge), n)
    runs = loss_runs(lost)
    # Bursts: about n·π_good·p_gb ≈ 830 of them; their mean (4) has a standard error near 0.12.
    assert abs(statistics.mean(runs) - ge.mean_burst) < 0.6
    # Losses are correlated (λ = 0.7), so the rate's standard error is about 0.0045.
    assert abs(sum(lost) / n - ge.loss_rate) < 0.025
    # The same rate lost independently comes in runs of about 1.2, not 4.
    independent = loss_runs(lost_flags(FaultSpec(loss=ge.loss_rate), n))
    assert statistics.mean(independent) < 1.4


def test_gilbert_elliott_with_lossy_states_combines_with_bernoulli_loss():
    n = 20_000
    spec = FaultSpec(loss=0.1, burst=GilbertElliott(0.1, 0.3, loss_in_good=0.05, loss_in_bad=0.6))
    lost = lost_flags(spec, n)
    assert abs(sum(lost) / n - spec.expected_loss) < 0.025


# ---------------------------------------------------------------- delay and jitter


def test_delay_holds_messages_until_the_clock_reaches_their_release():
    rig = Rig(FaultSpec(delay=0.5))
    rig.send(2)
    assert rig.sub.drain() == []  # arrived at t=0, due at 0.5
    assert rig.sub.pending == 2
    rig.clock.t = 0.3
    rig.sender.publish(key(1), b"late")  # arrives at 0.3, due at 0.8
    assert rig.sub.drain() == []
    rig.clock.t = 0.4999
    assert rig.sub.drain() == []
    rig.clock.t = 0.5
    assert [m.payload for m in rig.sub.drain()] == [b"\0\0\0\0", b"\0\0\0\1"]  # a tie: arrival order
    rig.clock.t = 0.79
    assert rig.sub.drain() == []
    rig.clock.t = 0.8
    assert [m.payload for m in rig.sub.drain()] == [b"late"]
    assert rig.bus.stats == FaultStats(delivered=3, delayed=3)


def release_times(spec, n, step, until, seed=1):
    rig = Rig(spec, seed=seed)
    rig.send(n)
    released = {}
    for k in range(round(until / step) + 1):
        rig.clock.t = k * step
        for s in seqs(rig.sub.drain()):
            released[s] = rig.clock.t
    return released, rig


def test_jitter_spreads_the_release_uniformly_around_the_delay():
    n, delay, jitter = 4000, 0.5, 0.2
    released, rig = release_times(FaultSpec(delay=delay, jitter=jitter), n, 0.001, 1.0)
    times = list(released.values())
    assert len(times) == n and rig.sub.stats.delayed == n
    assert min(times) >= delay - jitter and max(times) <= delay + jitter + 0.001
    assert abs(statistics.mean(times) - (delay + 0.0005)) < 0.01
    assert abs(statistics.pstdev(times) - jitter / math.sqrt(3)) < 0.005  # uniform on ±jitter
    order = sorted(released, key=lambda s: (released[s], s))
    assert order != sorted(released)  # jitter reorders


def test_a_late_drain_releases_in_release_time_order():
    spec = FaultSpec(delay=1.0, jitter=0.5)

    def run(drain_often):
        rig = Rig(spec, seed=4)
        out = []
        for t, first in ((0.0, 0), (0.6, 100)):
            rig.clock.t = t
            for i in range(first, first + 50):
                rig.sender.publish(key(0), i.to_bytes(4, "big"))
            out += rig.sub.drain()  # both runs take the messages in at the same times
        if drain_often:
            for k in range(70, 2200):
                rig.clock.t = k / 1000
                out += rig.sub.drain()
        else:
            rig.clock.t = 5.0
            out += rig.sub.drain()
        return seqs(out)

    often, once = run(True), run(False)
    assert sorted(once) == [*range(50), *range(100, 150)]
    assert once == often
    assert once != sorted(once)  # the windows overlap: some later arrivals overtake


# ---------------------------------------------------------------- duplication and reordering


def test_duplicates_are_counted_and_follow_their_original():
    n, p = 10_000, 0.3
    rig = Rig(FaultSpec(duplicate=p))
    rig.send(n)
    out = seqs(rig.sub.drain())
    stats = rig.sub.stats
    assert abs(stats.duplicated / n - p) < 4 * math.sqrt(p * (1 - p) / n)
    assert stats.delivered == len(out) == n + stats.duplicated
    twice = [a for a, b in itertools.pairwise(out) if a == b]
    assert len(twice) == stats.duplicated
    assert sorted(set(out)) == list(range(n)) and out == sorted(out)


def test_reordering_swaps_a_message_with_the_next_one():
    n, p = 10_000, 0.3
    rig = Rig(FaultSpec(reorder=p))
    rig.send(n)
    out = seqs(rig.sub.drain())
    stats = rig.sub.stats
    swaps = [(a, b) for a, b in itertools.pairwise(out) if a > b]
    assert all(a == b + 1 for a, b in swaps)  # each held message comes right after the next one
    assert len(swaps) + rig.sub.pending == stats.reordered
    assert sorted(out) == list(range(n - rig.sub.pending))
    # The message that overtakes is not itself held back, so the rate held is p / (1 + p).
    assert abs(stats.reordered / n - p / (1 + p)) < 0.02


def test_a_held_back_message_waits_for_the_next_one_across_drains():
    rig = Rig(FaultSpec(reorder=1.0))
    rig.send(1)
    assert rig.sub.drain() == [] and rig.sub.pending == 1
    rig.sender.publish(key(0), b"next")
    assert [m.payload for m in rig.sub.drain()] == [b"next", (0).to_bytes(4, "big")]
    assert rig.sub.stats == FaultStats(delivered=2, reordered=1)


# ---------------------------------------------------------------- partitions


def test_a_partition_blocks_exactly_the_cross_group_traffic_during_its_window():
    clock = Clock()
    network = LocalNetwork()
    spec = FaultSpec(partitions=(Partition(1.0, 2.0, ((0, 1), (2,))),))
    buses = [FaultyBus(network.connect(), r, spec, 3, clock, robot_from_key) for r in range(5)]
    subs = [bus.subscribe(PATTERN) for bus in buses]
    groups = {0: {0, 1}, 1: {0, 1}, 2: {2}, 3: {3, 4}, 4: {3, 4}}  # 3 and 4 are unlisted: together
    for tick in range(8):
        clock.t = tick * 0.5
        for r, bus in enumerate(buses):
            bus.publish(key(r), b"")
        inside = 1.0 <= clock.t < 2.0
        for r, sub in enumerate(subs):
            heard = [robot_from_key(m) for m in sub.drain()]
            assert heard == sorted(groups[r] if inside else range(5)), (clock.t, r)
    for r, bus in enumerate(buses):
        assert bus.stats.dropped_partition == 2 * (5 - len(groups[r]))  # two ticks inside
        assert bus.stats.delivered == 6 * 5 + 2 * len(groups[r])


def test_a_message_of_unknown_sender_crosses_every_partition():
    spec = FaultSpec(partitions=(Partition(0.0, math.inf, ((9,),)),))
    rig = Rig(spec, robot=9)
    clock_sub = rig.bus.subscribe("swarm/t/clock")
    rig.sender.publish("swarm/t/clock", b"tock")
    rig.sender.publish(key(0), b"blocked")
    rig.sender.publish(key(9), b"own")
    assert [m.payload for m in clock_sub.drain()] == [b"tock"]
    assert [m.payload for m in rig.sub.drain()] == [b"own"]


# ---------------------------------------------------------------- determinism

EVERYTHING = FaultSpec(
    loss=0.1,
    burst=GilbertElliott(0.05, 0.3),
    delay=0.15,
    jitter=0.1,
    duplicate=0.1,
    reorder=0.1,
    partitions=(Partition(2.0, 3.0, ((0, 1),)),),
)


def scripted(spec, seed, extra_subscription=False):
    """Four robots publish every 0.1 s for 5 s; what robot 3 receives, tick by tick, then 10 s later."""
    clock = Clock()
    network = LocalNetwork()
    senders = [network.connect() for _ in range(3)]
    bus = FaultyBus(network.connect(), 3, spec, seed, clock, robot_from_key)
    if extra_subscription:
        noise = bus.subscribe("swarm/t/robot/*/other")
    sub = bus.subscribe(PATTERN)
    ticks = []
    for tick in range(50):
        clock.t = tick / 10
        for r, sender in enumerate(senders):
            sender.publish(key(r), bytes([tick, r]))
            if extra_subscription:
                sender.publish(f"swarm/t/robot/{r}/other", b"")
        bus.publish(key(3), bytes([tick, 3]))
        ticks.append([m.payload for m in sub.drain()])
        if extra_subscription:
            noise.drain()
    clock.t += 10
    return [*ticks, [m.payload for m in sub.drain()]]


def test_same_seed_same_faults_and_another_seed_other_faults():
    first = scripted(EVERYTHING, seed=11)
    assert first == scripted(EVERYTHING, seed=11)
    assert first != scripted(EVERYTHING, seed=12)


def test_opening_another_subscription_changes_no_other_subscriptions_faults():
    assert scripted(EVERYTHING, 11) == scripted(EVERYTHING, 11, extra_subscription=True)


def test_turning_a_fault_on_does_not_change_the_draws_of_another():
    lossy = scripted(FaultSpec(loss=0.3), 5)
    more = scripted(FaultSpec(loss=0.3, duplicate=0.5, delay=0.2, jitter=0.2), 5)
    kept = {p for tick in lossy for p in tick}
    assert len(kept) < 0.8 * 200
    assert kept == {p for tick in more for p in tick}
    assert lossy != more


def test_robots_with_the_same_seed_get_different_faults():
    clock = Clock()
    network = LocalNetwork()
    buses = [FaultyBus(network.connect(), r, FaultSpec(loss=0.5), 1, clock, robot_from_key) for r in (1, 2)]
    subs = [bus.subscribe(PATTERN) for bus in buses]
    sender = network.connect()
    for i in range(200):
        sender.publish(key(0), i.to_bytes(4, "big"))
    a, b = (seqs(sub.drain()) for sub in subs)
    assert a != b


# ---------------------------------------------------------------- property

probabilities = st.floats(0.0, 1.0)


@st.composite
def partitions(draw):
    labels = draw(st.lists(st.sampled_from([None, 0, 1, 2]), min_size=4, max_size=4))
    groups = tuple(tuple(r for r, label in enumerate(labels) if label == g) for g in range(3) if g in labels)
    if not groups:
        groups = ((0,),)
    start = draw(st.floats(0.0, 3.0))
    return Partition(start, start + draw(st.floats(0.1, 3.0)), groups)


specs = st.builds(
    FaultSpec,
    loss=probabilities,
    burst=st.none() | st.builds(GilbertElliott, probabilities, probabilities, probabilities, probabilities),
    partitions=st.lists(partitions(), max_size=2).map(tuple),
)


def is_subsequence(sub, seq):
    it = iter(seq)
    return all(any(x == y for y in it) for x in sub)


@settings(max_examples=150, deadline=None)
@given(
    spec=specs,
    seed=st.integers(0, 2**32),
    receiver=st.integers(0, 3),
    traffic=st.lists(st.lists(st.integers(0, 3), max_size=6), max_size=30),
)
def test_without_delay_duplicates_or_reordering_delivery_is_an_ordered_subsequence(
    spec, seed, receiver, traffic
):
    clock = Clock()
    network = LocalNetwork()
    senders = [network.connect() for _ in range(4)]
    inner = network.connect()
    raw = inner.subscribe(PATTERN)
    sub = FaultyBus(inner, receiver, spec, seed, clock, robot_from_key).subscribe(PATTERN)
    delivered, expected = [], []
    for tick, publishers in enumerate(traffic):
        clock.t = tick * 0.2
        for n, r in enumerate(publishers):
            senders[r].publish(key(r), bytes([tick, n]))
        got, everything = sub.drain(), raw.drain()
        assert is_subsequence(got, everything)
        delivered += got
        expected += everything
    assert is_subsequence(delivered, expected)
    stats = sub.stats
    assert stats.delivered + stats.dropped_loss + stats.dropped_partition == len(expected)
    assert sub.pending == 0
