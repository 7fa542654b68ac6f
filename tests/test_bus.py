"""The bus contract (comms/bus.py), run against every transport by the same tests.

Each test publishes, settles, then drains: the discipline under which every
transport delivers exactly the same thing (contract item 5).
"""

import pytest

from comms import keys
from comms.bus import BusClosedError, LocalNetwork, check_key, key_matches
from comms.zenoh_bus import ZenohConfig, ZenohNetwork

TRANSPORTS = {
    "local": LocalNetwork,
    "zenoh": ZenohNetwork,
    "zenoh-peer": lambda lockstep=False: ZenohNetwork(ZenohConfig(mode="peer"), lockstep=lockstep),
}


@pytest.fixture(params=list(TRANSPORTS))
def network(request):
    net = TRANSPORTS[request.param]()
    yield net
    net.close()


@pytest.fixture
def buses(network):
    return [network.connect() for _ in range(3)]


def payloads(sub):
    return [m.payload for m in sub.drain()]


def test_a_message_reaches_every_matching_subscriber_including_its_own_publisher(network, buses):
    a, _b, c = buses
    subs = [bus.subscribe("swarm/x/robot/*/symbols") for bus in buses]
    other = c.subscribe("swarm/x/robot/*/heartbeat")
    a.publish("swarm/x/robot/0/symbols", b"hello")
    network.settle()
    for sub in subs:
        assert [(m.key, m.payload) for m in sub.drain()] == [("swarm/x/robot/0/symbols", b"hello")]
    assert other.drain() == []


def test_order_is_kept_and_drain_empties(network, buses):
    a, b, _ = buses
    sub = b.subscribe("k/**")
    for i in range(50):
        a.publish(f"k/{i % 3}", bytes([i]))
    network.settle()
    assert [p[0] for p in payloads(sub)] == list(range(50))
    assert sub.drain() == []


def test_one_drain_is_grouped_by_publisher_in_connection_order(network, buses):
    a, b, c = buses
    sub = a.subscribe("k/*")
    order = {a: 0, b: 1, c: 2}  # connection order
    for i in range(3):
        for bus in (c, a, b):
            bus.publish(f"k/{order[bus]}", bytes([order[bus], i]))
    network.settle()
    assert payloads(sub) == [bytes([order[bus], i]) for bus in (a, b, c) for i in range(3)]


def test_a_subscription_hears_what_is_published_right_after_it_is_made(network, buses):
    a, b, c = buses
    for i in range(10):
        sub = b.subscribe(f"fresh/{i}")
        a.publish(f"fresh/{i}", b"a")
        c.publish(f"fresh/{i}", b"c")
        network.settle()
        assert payloads(sub) == [b"a", b"c"]


def test_settle_delivers_everything_published_before_it(network, buses):
    subs = [bus.subscribe("swarm/**") for bus in buses]
    for i in range(300):
        bus = buses[i % 3]
        bus.publish(f"swarm/{bus.id}/n", i.to_bytes(2, "little"))
    network.settle()
    expected = [i.to_bytes(2, "little") for j in range(3) for i in range(j, 300, 3)]
    for sub in subs:
        assert payloads(sub) == expected


def test_closed_subscription_and_bus(network, buses):
    a, b, _ = buses
    sub = b.subscribe("k")
    sub.close()
    sub.close()
    a.publish("k", b"x")
    network.settle()
    assert sub.drain() == []
    a.close()
    a.close()
    for use in (
        lambda: a.publish("k", b"x"),
        lambda: a.subscribe("k"),
        lambda: a.announce("k"),
        lambda: a.watch("k"),
    ):
        with pytest.raises(BusClosedError):
            use()
    network.settle()


def test_closing_a_bus_delivers_what_it_sent_first(network, buses):
    a, b, _ = buses
    sub = b.subscribe("k")
    a.publish("k", b"last words")
    a.close()
    network.settle()
    assert payloads(sub) == [b"last words"]


def test_presence_starts_with_what_is_alive_and_follows_changes(network, buses):
    a, b, c = buses
    token = a.announce("swarm/x/presence/0")
    b.announce("swarm/x/presence/1")
    c.announce("swarm/y/presence/2")
    network.settle()
    watch = c.watch("swarm/x/presence/*")
    assert watch.drain() == [("swarm/x/presence/0", True), ("swarm/x/presence/1", True)]
    assert watch.drain() == []
    own = c.announce("swarm/x/presence/2")
    token.close()
    token.close()
    network.settle()
    assert watch.drain() == [("swarm/x/presence/0", False), ("swarm/x/presence/2", True)]
    own.close()
    b.close()
    network.settle()
    assert watch.drain() == [("swarm/x/presence/1", False), ("swarm/x/presence/2", False)]


def test_a_key_is_present_while_any_token_announces_it(network, buses):
    a, b, c = buses
    watch = c.watch("p/*")
    first, second = a.announce("p/k"), b.announce("p/k")
    network.settle()
    assert watch.drain() == [("p/k", True)]
    first.close()
    network.settle()
    assert watch.drain() == []
    second.close()
    network.settle()
    assert watch.drain() == [("p/k", False)]


def test_a_closed_watch_reports_nothing(network, buses):
    a, b, _ = buses
    watch = b.watch("p/**")
    watch.close()
    a.announce("p/x")
    network.settle()
    assert watch.drain() == []


@pytest.mark.parametrize("bad", ["", "/a", "a/", "a//b", "a/$x", "@swarm/settle/x"])
def test_every_operation_refuses_bad_keys(network, buses, bad):
    bus = buses[0]
    for use in (lambda key: bus.publish(key, b"x"), bus.subscribe, bus.announce, bus.watch):
        with pytest.raises(ValueError, match="invalid key"):
            use(bad)
    with pytest.raises(ValueError, match="invalid key"):
        bus.publish("a/*", b"x")
    with pytest.raises(ValueError, match="timeout"):
        network.settle(timeout=0)


def test_a_key_routed_once_is_still_checked_before_it_is_routed_again(network, buses):
    """The in-process network checks a key when it first routes it; a route dropped (a new
    subscription) is rebuilt and a bad key is refused, whatever was published before."""
    bus = buses[0]
    sub = buses[1].subscribe("a/*")
    for payload in (b"1", b"2"):
        bus.publish("a/b", payload)  # the second time on its route
    buses[1].subscribe("c")  # every route is dropped
    bus.publish("a/b", b"3")
    for bad in ("a//b", "", 7):
        with pytest.raises(ValueError, match="invalid key"):
            bus.publish(bad, b"x")
    network.settle()
    assert [m.payload for m in sub.drain()] == [b"1", b"2", b"3"]


def test_settle_with_nothing_sent_and_closing_twice(network, buses):
    network.settle()
    network.close()
    network.close()
    with pytest.raises(BusClosedError):
        network.connect()
    with pytest.raises(BusClosedError):
        buses[0].publish("k", b"x")


@pytest.mark.parametrize(
    ("pattern", "key", "expected"),
    [
        ("a/*/c", "a/b/c", True),
        ("a/*/c", "a/b/d/c", False),
        ("a/**/c", "a/c", True),
        ("a/**/c", "a/b/d/c", True),
        ("a/**", "a", True),
        ("*", "a/b", False),
        ("a/b", "a/b", True),
    ],
)
def test_key_expressions(pattern, key, expected):
    assert key_matches(pattern, key) is expected


@pytest.mark.parametrize("bad", ["", "/a", "a/", "a//b", "a/*", "a/$x", "a/@b", "a/x#", "a/x?"])
def test_bad_keys_are_refused(bad):
    with pytest.raises(ValueError, match="invalid key"):
        check_key(bad)


def test_the_project_keys():
    assert keys.symbols("s", 3) == "swarm/s/robot/3/symbols"
    assert keys.command("s", 1) == "swarm/s/robot/1/command"
    assert keys.election("s", 7) == "swarm/s/robot/7/election"
    assert keys.election("s", 7, 2) == "swarm/s/robot/7/election/2"
    assert key_matches(keys.election_pattern("s"), keys.election("s", 7, 2))
    assert key_matches(keys.election_pattern("s"), keys.election("s", 7))
    assert keys.presence("s", 0) == "swarm/s/presence/0"
    assert key_matches(keys.presence("s", "*"), keys.presence("s", 12))
    for bad in (
        lambda: keys.symbols("a/b", 1),
        lambda: keys.symbols("s", -1),
        lambda: keys.election("s", "x"),
    ):
        with pytest.raises(ValueError):
            bad()
    with pytest.raises(ValueError):
        keys.command("s", True)


@pytest.mark.parametrize("transport", sorted(TRANSPORTS))
def test_in_lockstep_a_tick_reads_only_what_was_settled(transport):
    with TRANSPORTS[transport](lockstep=True) as network:
        a, b = network.connect(), network.connect()
        sub = b.subscribe("k")
        network.settle()
        for tick in range(20):
            a.publish("k", bytes([tick]))
            assert sub.drain() == []  # published in this tick: not before the barrier
            network.settle()
            assert payloads(sub) == [bytes([tick])]


def test_an_in_process_watch_reports_what_changed_since_its_last_drain_and_nothing_else():
    """Read from the network's log of keys that came and went, it reports as comparing every token would."""
    network = LocalNetwork()
    watcher, other = network.connect(), network.connect()
    watch = watcher.watch("swarm/s/presence/*")
    tokens = {i: other.announce(f"swarm/s/presence/{i}") for i in range(5)}
    other.announce("swarm/t/presence/9")  # another swarm's: not this pattern
    assert watch.drain() == [(f"swarm/s/presence/{i}", True) for i in range(5)]
    assert watch.drain() == []
    tokens[3].close()
    brief = other.announce("swarm/s/presence/7")
    brief.close()  # came and went between two drains: no news
    twice = other.announce("swarm/s/presence/1")  # a second token on a present key
    assert watch.drain() == [("swarm/s/presence/3", False)]
    tokens[1].close()
    assert watch.drain() == []  # still present through its second token
    twice.close()
    assert watch.drain() == [("swarm/s/presence/1", False)]
