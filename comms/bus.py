"""The bus contract every transport keeps, and the in-process transport.

A robot holds one :class:`Bus` (for Zenoh: one session). It publishes bytes on
a key and subscribes to key *patterns*; a subscription never calls back into
the robot: arrivals wait in the subscription until the robot drains them,
once per tick, so the simulation loop stays in control and a slow robot can
never block the transport.

Keys follow Zenoh's key-expression rules, so the same keys work on every
transport: chunks separated by ``/``, no empty chunk, no leading or trailing
``/``; in a pattern ``*`` matches exactly one chunk and ``**`` any number of
chunks (zero included).

The contract (tested against every transport by the same suite):

1. a message published on ``key`` reaches every open subscription whose
   pattern matches ``key``, including the publisher's own;
2. messages from one publisher arrive in the order they were published;
3. :meth:`Subscription.drain` returns what arrived since the last drain, and
   never blocks;
4. after ``close()`` a subscription receives nothing and a bus publishes
   nothing (publishing raises :class:`BusClosedError`).
"""

from __future__ import annotations

import re
from collections import deque
from dataclasses import dataclass
from typing import Protocol

_CHUNK = re.compile(r"^[^/*$#?]+$")


class BusClosedError(RuntimeError):
    """Raised on publishing or subscribing through a closed bus."""


@dataclass(frozen=True)
class Message:
    """One delivered message: the key it was published on and its bytes."""

    key: str
    payload: bytes


class Subscription(Protocol):
    """What :meth:`Bus.subscribe` returns."""

    def drain(self) -> list[Message]:
        """Everything that arrived since the last drain, oldest first; never blocks."""
        ...

    def close(self) -> None:
        """Stop receiving; idempotent."""
        ...


class Bus(Protocol):
    """One robot's connection to the others."""

    def publish(self, key: str, payload: bytes) -> None:
        """Send ``payload`` on ``key`` (a key, not a pattern)."""
        ...

    def subscribe(self, pattern: str) -> Subscription:
        """Receive everything published on keys matching ``pattern``."""
        ...

    def close(self) -> None:
        """Close every subscription and the connection; idempotent."""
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
    return _match(pattern.split("/"), key.split("/"))


def _match(p: list[str], k: list[str]) -> bool:
    if not p:
        return not k
    if p[0] == "**":
        return any(_match(p[1:], k[i:]) for i in range(len(k) + 1))
    return bool(k) and (p[0] == "*" or p[0] == k[0]) and _match(p[1:], k[1:])


class LocalNetwork:
    """An in-process medium: the buses connected to it hear each other, instantly.

    Deterministic by construction (delivery happens inside ``publish``, in
    publication order), which is what makes it the fast path for simulations
    and tests; it keeps the same contract as the Zenoh transport.
    """

    def __init__(self) -> None:
        self._subscriptions: list[_LocalSubscription] = []

    def connect(self) -> LocalBus:
        """A new bus on this network (one per robot, like a Zenoh session)."""
        return LocalBus(self)

    def settle(self, timeout: float = 0.0) -> None:
        """The per-tick barrier; a no-op here, since delivery happens inside ``publish``."""

    def _deliver(self, message: Message) -> None:
        for sub in self._subscriptions:
            if key_matches(sub.pattern, message.key):
                sub.queue.append(message)


class _LocalSubscription:
    def __init__(self, network: LocalNetwork, pattern: str) -> None:
        self.pattern = pattern
        self.queue: deque[Message] = deque()
        self._network = network
        network._subscriptions.append(self)

    def drain(self) -> list[Message]:
        out = list(self.queue)
        self.queue.clear()
        return out

    def close(self) -> None:
        if self in self._network._subscriptions:
            self._network._subscriptions.remove(self)
        self.queue.clear()


class LocalBus:
    """A robot's connection to a :class:`LocalNetwork`."""

    def __init__(self, network: LocalNetwork) -> None:
        self._network = network
        self._subscriptions: list[_LocalSubscription] = []
        self._closed = False

    def publish(self, key: str, payload: bytes) -> None:
        """Deliver ``payload`` to every matching subscription on the network."""
        if self._closed:
            raise BusClosedError("publish on a closed bus")
        self._network._deliver(Message(check_key(key), bytes(payload)))

    def subscribe(self, pattern: str) -> Subscription:
        """Subscribe to ``pattern``; drain the result once per tick."""
        if self._closed:
            raise BusClosedError("subscribe on a closed bus")
        sub = _LocalSubscription(self._network, check_key(pattern, pattern=True))
        self._subscriptions.append(sub)
        return sub

    def close(self) -> None:
        """Close this bus and its subscriptions."""
        for sub in self._subscriptions:
            sub.close()
        self._subscriptions.clear()
        self._closed = True
