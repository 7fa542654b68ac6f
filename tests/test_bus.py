"""The bus contract, run against every transport (the Zenoh one joins when it lands)."""

import pytest

from comms.bus import BusClosedError, LocalNetwork, check_key, key_matches


@pytest.fixture(params=["local"])
def buses(request):
    network = LocalNetwork()
    made = [network.connect() for _ in range(3)]
    yield made
    for bus in made:
        bus.close()


def test_a_message_reaches_every_matching_subscriber_including_its_own_publisher(buses):
    a, _b, c = buses
    subs = [bus.subscribe("swarm/x/robot/*/symbols") for bus in buses]
    other = c.subscribe("swarm/x/robot/*/heartbeat")
    a.publish("swarm/x/robot/0/symbols", b"hello")
    for sub in subs:
        assert [(m.key, m.payload) for m in sub.drain()] == [("swarm/x/robot/0/symbols", b"hello")]
    assert other.drain() == []


def test_order_is_kept_and_drain_empties(buses):
    a, b, _ = buses
    sub = b.subscribe("k/**")
    for i in range(50):
        a.publish(f"k/{i % 3}", bytes([i]))
    assert [m.payload[0] for m in sub.drain()] == list(range(50))
    assert sub.drain() == []


def test_closed_subscription_and_bus(buses):
    a, b, _ = buses
    sub = b.subscribe("k")
    sub.close()
    a.publish("k", b"x")
    assert sub.drain() == []
    a.close()
    with pytest.raises(BusClosedError):
        a.publish("k", b"x")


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


@pytest.mark.parametrize("bad", ["", "/a", "a/", "a//b", "a/*", "a/$x"])
def test_bad_keys_are_refused(bad):
    with pytest.raises(ValueError, match="invalid key"):
        check_key(bad)
