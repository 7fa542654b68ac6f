"""The bus contract every transport keeps, and the in-process transport.

A robot holds one :class:`Bus` (for Zenoh: one session), got from a
:class:`Network` by ``network.connect()``. It publishes bytes on a key and
subscribes to key *patterns*; a subscription never calls back into the robot:
arrivals wait in the subscription until the robot drains them, once per tick,
so the simulation loop stays in control and a slow robot can never block the
transport. A bus also *announces* its presence on a key (a token) and
*watches* a pattern to learn who comes and goes.

Keys follow Zenoh's key-expression rules, so the same keys work on every
transport: chunks separated by ``/``, no empty chunk, no leading or trailing
``/``; in a pattern ``*`` matches exactly one chunk and ``**`` any number of
chunks (zero included). Chunks starting with ``@`` are refused: Zenoh keeps
them verbatim (no wildcard matches them) and the transports use ``@swarm/...``
for their own bookkeeping.

The contract (tested against every transport by the same suite):

1. a message published on ``key`` reaches every open subscription whose
   pattern matches ``key``, including the publisher's own; a subscription
   hears everything published after ``subscribe`` returned;
2. messages from one publisher arrive in the order they were published;
3. :meth:`Subscription.drain` returns what arrived since the last drain and
   never blocks. What one drain returns is grouped by publisher, in the order
   the publishing buses connected to the network (:attr:`Bus.id`), each
   publisher's messages in publication order; a message from outside the
   network (no bus id) comes after, in arrival order;
4. after ``close()`` a subscription receives nothing and a bus publishes
   nothing (publishing raises :class:`BusClosedError`);
5. ``network.settle()`` returns once everything the network's buses published,
   announced or withdrew before the call has reached every matching
   subscription and watch: the next drain returns it. On a network opened in
   *lockstep* (``lockstep=True``), a message a bus of the network publishes
   *after* the last settle is also held back by every drain until the next
   settle, even if it has already arrived (on the in-process network it always
   has; over Zenoh it may have, by chance);
6. a key is *present* while at least one open token announces it
   (``token.close()`` or closing its bus withdraws a token);
   :meth:`PresenceWatch.drain` returns ``(key, present)`` for each key whose
   presence differs from what the previous drain of that watch reported (the
   first drain: every key present), sorted by key. A key that comes and goes
   between two drains is not reported: the changes of different buses
   interleave differently on a network, their outcome does not;
7. :meth:`Bus.dropped` counts, by reason, what the transport itself dropped
   as hostile before any subscription saw it (over Zenoh: a sample whose
   attachment is not the transport's stamp, ``bad_attachment``; a barrier
   marker that is not one, ``bad_marker``). The in-process network has no
   outside: it drops nothing.

Items 3 and 5 make a simulation deterministic on every transport: on networks
in lockstep, if each tick ends with ``network.settle()``, every drain of the
next tick returns exactly the same messages in the same order on every
transport, however the robots' publishes and drains interleave within a tick.
"""

from __future__ import annotations

import functools
import re
from collections import Counter, deque
from dataclasses import dataclass
from typing import Protocol

_CHUNK = re.compile(r"^[^/*$#?@][^/*$#?]*$")


class BusClosedError(RuntimeError):
    """Raised on using a closed bus."""


@dataclass(frozen=True)
class Message:
    """One delivered message: the key it was published on and its bytes."""

    key: str
    payload: bytes


class Subscription(Protocol):
    """What :meth:`Bus.subscribe` returns."""

    def drain(self) -> list[Message]:
        """Everything that arrived since the last drain (contract item 3); never blocks."""
        ...

    def close(self) -> None:
        """Stop receiving; idempotent."""
        ...


class Token(Protocol):
    """What :meth:`Bus.announce` returns: the key is present while the token is open."""

    key: str

    def close(self) -> None:
        """Withdraw the announcement; idempotent."""
        ...


class PresenceWatch(Protocol):
    """What :meth:`Bus.watch` returns."""

    def drain(self) -> list[tuple[str, bool]]:
        """``(key, alive)`` changes since the last drain (contract item 6); never blocks."""
        ...

    def close(self) -> None:
        """Stop watching; idempotent."""
        ...


class Bus(Protocol):
    """One robot's connection to the others."""

    id: int
    """The bus's rank on its network (0, 1, ... in connection order): the drain order."""

    def publish(self, key: str, payload: bytes) -> None:
        """Send ``payload`` on ``key`` (a key, not a pattern)."""
        ...

    def subscribe(self, pattern: str) -> Subscription:
        """Receive everything published on keys matching ``pattern`` from now on."""
        ...

    def announce(self, key: str) -> Token:
        """Be present on ``key`` until the token (or the bus) is closed."""
        ...

    def watch(self, pattern: str) -> PresenceWatch:
        """Follow which keys matching ``pattern`` are present."""
        ...

    def dropped(self) -> Counter[str]:
        """What the transport dropped as hostile, by reason (contract item 7)."""
        ...

    def close(self) -> None:
        """Close every subscription, watch and token, and the connection; idempotent."""
        ...


class Network(Protocol):
    """Where buses come from: one per robot."""

    def connect(self) -> Bus:
        """A new bus that hears and is heard by every open bus of this network."""
        ...

    def settle(self, timeout: float = 5.0) -> None:
        """Block until everything sent before the call is drainable (contract item 5)."""
        ...

    def close(self) -> None:
        """Close every bus; idempotent."""
        ...


def check_key(key: str, pattern: bool = False) -> str:
    """Return ``key`` if it is a valid key (or key pattern), else raise ``ValueError``.

    >>> check_key("swarm/a/robot/3/symbols")
    'swarm/a/robot/3/symbols'
    >>> check_key("swarm/*/robot/**", pattern=True)
    'swarm/*/robot/**'
    >>> check_key("swarm//x")
    Traceback (most recent call last):
    ...
    ValueError: invalid key 'swarm//x': empty chunk
    """
    if not isinstance(key, str) or not key:
        raise ValueError(f"invalid key {key!r}: empty")
    for chunk in key.split("/"):
        if not chunk:
            raise ValueError(f"invalid key {key!r}: empty chunk")
        if pattern and chunk in ("*", "**"):
            continue
        if not _CHUNK.match(chunk):
            raise ValueError(f"invalid key {key!r}: chunk {chunk!r} has a reserved character")
    return key


def key_matches(pattern: str, key: str) -> bool:
    """Whether ``key`` matches the key-expression ``pattern`` (``*`` one chunk, ``**`` any).

    >>> key_matches("swarm/*/symbols", "swarm/3/symbols")
    True
    >>> key_matches("swarm/**", "swarm")
    True
    >>> key_matches("swarm/*", "swarm/3/symbols")
    False
    """
    return _matches(pattern, key)


@functools.lru_cache(maxsize=4096)
def _matches(pattern: str, key: str) -> bool:
    """:func:`key_matches`, remembered: a swarm uses a few keys and patterns over and over."""
    return _match(pattern.split("/"), key.split("/"))


def _match(p: list[str], k: list[str]) -> bool:
    if not p:
        return not k
    if p[0] == "**":
        return any(_match(p[1:], k[i:]) for i in range(len(k) + 1))
    return bool(k) and (p[0] == "*" or p[0] == k[0]) and _match(p[1:], k[1:])


def presence_changes(reported: set[str], present: set[str]) -> list[tuple[str, bool]]:
    """What a watch's drain returns (contract item 6): the keys whose presence changed, sorted.

    >>> presence_changes({"a", "b"}, {"b", "c"})
    [('a', False), ('c', True)]
    """
    return sorted((key, key in present) for key in reported ^ present)


class LocalNetwork:
    """An in-process medium: the buses connected to it hear each other, instantly.

    Args:
        lockstep: hold what is published after a settle until the next one
            (item 5 of the contract), as a simulation's ticks need.

    Deterministic by construction (delivery happens inside ``publish``, in
    publication order), which is what makes it the fast path for simulations
    and tests; it keeps the same contract as the Zenoh transport.
    """

    def __init__(self, lockstep: bool = False) -> None:
        self.lockstep = lockstep
        self._subscriptions: list[_LocalSubscription] = []
        self._routes: dict[str, list[_LocalSubscription]] = {}  # key → its subscribers, until one changes
        self._present: dict[str, int] = {}
        self._presence_log: list[str] = []  # every key that became present or absent, in order
        self._buses: list[LocalBus] = []
        self._next_id = 0
        self._closed = False
        self.watermarks: dict[int, int] = {}
        """Per bus id, how many of its messages the last settle made drainable."""
        self.closed_marks: dict[int, int] = {}
        self._changes = 0  # buses connected or closed, messages published: what moves the watermarks
        self._settled = -1  # the count the watermarks were last worked out at

    def connect(self) -> LocalBus:
        """A new bus on this network (one per robot, like a Zenoh session)."""
        if self._closed:
            raise BusClosedError("connect on a closed network")
        bus = LocalBus(self, self._next_id)
        self._next_id += 1
        self._buses.append(bus)
        self._changes += 1
        return bus

    def settle(self, timeout: float = 5.0) -> None:
        """Make everything published so far drainable (delivery itself already happened in ``publish``).

        What a bus publishes after a settle is held until the next one, on
        every transport: so a simulation tick's messages are read in the next
        tick, whatever order the robots run in.
        """
        if timeout <= 0:
            raise ValueError(f"timeout must be positive, got {timeout}")
        if self._settled != self._changes:  # most ticks nobody published: the marks stand
            self.watermarks = {**self.closed_marks, **{bus.id: bus._seq for bus in self._buses}}
            self._settled = self._changes

    def close(self) -> None:
        """Close every bus; idempotent."""
        for bus in list(self._buses):
            bus.close()
        self._closed = True

    def __enter__(self) -> LocalNetwork:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def _deliver(self, source: int, seq: int, key: str, payload: bytes) -> None:
        """Queue ``payload``, published on ``key``, for every subscription that matches.

        A key is checked (:func:`check_key`) when it is first routed: a key the routes hold was
        valid then and still is, so a robot publishing on the same keys every tick is not
        checked again every tick (1.5 µs a frame, timed alone).
        """
        route = self._routes.get(key) if isinstance(key, str) else None
        if route is None:
            check_key(key)
            route = self._routes[key] = [sub for sub in self._subscriptions if key_matches(sub.pattern, key)]
        message = Message(key, payload)
        for sub in route:
            sub.queue.append((source, seq, message))
        self._changes += 1

    def _presence(self, key: str, delta: int) -> None:
        before = self._present.get(key, 0)
        after = before + delta
        if bool(before) != bool(after):
            self._presence_log.append(key)
        if after:
            self._present[key] = after
        else:
            del self._present[key]


class _LocalSubscription:
    def __init__(self, network: LocalNetwork, pattern: str) -> None:
        self.pattern = pattern
        self.queue: deque[tuple[int, int, Message]] = deque()
        self._network = network
        network._subscriptions.append(self)
        network._routes.clear()

    def drain(self) -> list[Message]:
        if not self.queue:
            return []
        if not self._network.lockstep:
            out = sorted(self.queue, key=lambda item: item[:2])
            self.queue.clear()
            return [message for _, _, message in out]
        marks = self._network.watermarks
        ready = [item for item in self.queue if item[1] < marks.get(item[0], 0)]
        if len(ready) < len(self.queue):  # published since the last settle: held for the next tick
            held = [item for item in self.queue if item[1] >= marks.get(item[0], 0)]
            self.queue = deque(held)
        else:
            self.queue.clear()
        return [message for _, _, message in sorted(ready, key=lambda item: item[:2])]

    def close(self) -> None:
        if self in self._network._subscriptions:
            self._network._subscriptions.remove(self)
            self._network._routes.clear()
        self.queue.clear()


class _LocalWatch:
    def __init__(self, network: LocalNetwork, pattern: str) -> None:
        self.pattern = pattern
        self._network = network
        self._reported: set[str] = set()
        self._closed = False
        self._seen = 0  # how much of the network's presence log it has read

    def drain(self) -> list[tuple[str, bool]]:
        log = self._network._presence_log
        if self._closed or self._seen == len(log):
            return []  # no key came or went since the last drain (most ticks): nothing changed
        # Only the keys that came or went since the last drain can have changed: O(changes), not O(tokens).
        touched = {key for key in log[self._seen :] if key_matches(self.pattern, key)}
        self._seen = len(log)
        present = {key for key in touched if key in self._network._present}
        reported = touched & self._reported
        out = presence_changes(reported, present)
        self._reported = (self._reported - touched) | present
        return out

    def close(self) -> None:
        self._closed = True


class _LocalToken:
    def __init__(self, bus: LocalBus, key: str) -> None:
        self.key = key
        self._bus = bus
        bus._network._presence(key, +1)

    def close(self) -> None:
        if self in self._bus._tokens:
            self._bus._tokens.remove(self)
            self._bus._network._presence(self.key, -1)


class LocalBus:
    """A robot's connection to a :class:`LocalNetwork`."""

    def __init__(self, network: LocalNetwork, bus_id: int) -> None:
        self.id = bus_id
        self._network = network
        self._subscriptions: list[_LocalSubscription] = []
        self._routes: dict[str, list[_LocalSubscription]] = {}  # key → its subscribers, until one changes
        self._watches: list[_LocalWatch] = []
        self._tokens: list[_LocalToken] = []
        self._seq = 0
        self._closed = False

    def _check_open(self, what: str) -> None:
        if self._closed:
            raise BusClosedError(f"{what} on a closed bus")

    def publish(self, key: str, payload: bytes) -> None:
        """Deliver ``payload`` to every matching subscription on the network."""
        self._check_open("publish")
        self._network._deliver(self.id, self._seq, key, bytes(payload))
        self._seq += 1

    def subscribe(self, pattern: str) -> Subscription:
        """Subscribe to ``pattern``; drain the result once per tick."""
        self._check_open("subscribe")
        sub = _LocalSubscription(self._network, check_key(pattern, pattern=True))
        self._subscriptions.append(sub)
        return sub

    def announce(self, key: str) -> Token:
        """Make ``key`` present for every watch on the network until the token closes."""
        self._check_open("announce")
        token = _LocalToken(self, check_key(key))
        self._tokens.append(token)
        return token

    def watch(self, pattern: str) -> PresenceWatch:
        """Follow the presence of keys matching ``pattern``; drain once per tick."""
        self._check_open("watch")
        watch = _LocalWatch(self._network, check_key(pattern, pattern=True))
        self._watches.append(watch)
        return watch

    def dropped(self) -> Counter[str]:
        """Nothing: an in-process network has no outside to send it junk."""
        return Counter()

    def close(self) -> None:
        """Close this bus, its subscriptions and watches, and withdraw its tokens."""
        for sub in self._subscriptions:
            sub.close()
        for watch in self._watches:
            watch.close()
        for token in list(self._tokens):
            token.close()
        self._subscriptions.clear()
        self._watches.clear()
        self._closed = True
        if self in self._network._buses:
            self._network._buses.remove(self)
            self._network.closed_marks[self.id] = self._seq  # released by the next settle
            self._network._changes += 1
