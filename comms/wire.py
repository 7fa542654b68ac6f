"""The wire format: one versioned, compact binary frame for every message robots exchange.

Every frame is a fixed 36-byte header, an opaque payload, and, when the swarm
has a key, a 16-byte truncated HMAC-SHA256 tag over everything before it
(layout in ``docs/wire.md``; :func:`layout_table` prints the header table the
document quotes). Big-endian throughout.

:func:`decode` is the only way bytes become a :class:`Frame`, and it raises
:class:`WireError` (a ``ValueError``) for *any* malformed, unauthenticated,
forged or foreign input, never anything else, so a receiver can drop and count
instead of crashing. :class:`ReplayGuard` then drops what is authentic but old.

Replays are stopped at three levels. The header carries the **run** (a random
64-bit id the run's starter draws: ``Run``, or the world process), and a
receiver that holds a :class:`RunKey` refuses a frame of any other run, so a
capture from yesterday's run with the same key is worthless today. Within a
run, each sending stream has a random 32-bit **epoch** (drawn when it starts:
a robot that reboots gets a new one) and per sender and kind the receiver
keeps the highest ``(term, seq)`` of the sender's current epoch: a frame that
does not exceed it is a replay. A frame of another epoch is the sender's new
stream only if it is stamped later than everything of the current one (the
run has one clock); the old epoch is then retired for good.

The payload is opaque here: this module knows frames, not robots.

>>> frame = Frame(Kind.HEARTBEAT, term=3, sender=7, seq=41, stamp=12.5, payload=b"hi", run=9, epoch=5)
>>> decode(encode(frame, key=b"k"), key=b"k") == frame
True
>>> decode(encode(frame), key=b"k")
Traceback (most recent call last):
...
comms.wire.WireError: unauthenticated frame: the swarm has a key, the frame has no tag
>>> decode(encode(frame, key=b"k"), key=RunKey(b"k", run=10))
Traceback (most recent call last):
...
comms.wire.WireError: replayed frame: it is of run 0x9, this is run 0xa
"""

from __future__ import annotations

import hashlib
import hmac
import math
import struct
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum

VERSION = 2
RESERVED_SENDER = 0xFFFF
"""The one sender id that is no robot: the operator's commands and the world's sensor frames use it."""

HEADER = struct.Struct(">BBBxQIIHHId")
"""version, kind, flags, (pad), run, epoch, term, sender, payload length, seq, stamp: 36 bytes."""
TAG_SIZE = 16
MAX_PAYLOAD = 0xFFFF
FLAG_TAG = 0x01
RETIRED_EPOCHS = 64
"""Retired epochs a guard remembers per sender (a reboot each); older ones are stamped too early anyway."""


class Kind(IntEnum):
    """What a frame carries; the payload's layout belongs to its kind's owner."""

    SYMBOLS = 1
    KEYFRAME = 2
    HEARTBEAT = 3
    PREVOTE_REQUEST = 4
    PREVOTE = 5
    VOTE_REQUEST = 6
    VOTE = 7
    TRANSFER = 8
    COMMAND = 9
    SENSOR = 10
    DRIVE = 11
    FORMATION = 12


_KINDS = {int(kind): kind for kind in Kind}
"""Each kind by its number: what a frame's header byte names (a dictionary look-up, not a call of
the enum, which costs a received frame several microseconds)."""


class WireError(ValueError):
    """A frame to drop; ``reason``: ``malformed``, ``unauthenticated``, ``forged`` or ``replayed``."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason} frame: {detail}")
        self.reason = reason


@dataclass(frozen=True)
class RunKey:
    """What seals and checks the frames of one run: the swarm's secret and the run's id.

    Frames encoded with it carry ``run`` in their header and, unless ``secret``
    is empty (a keyless swarm), a tag made with ``secret``; decoding with it
    refuses a frame of any other run as ``replayed``. ``secret`` is the
    scenario's ``comms.key`` in UTF-8, used as the HMAC key as it is.

    >>> RunKey.of("relay-demo-key", 7)
    RunKey(secret=b'relay-demo-key', run=7)
    """

    secret: bytes = b""
    run: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.secret, bytes):
            raise ValueError(f"a run key's secret is bytes, got {type(self.secret).__name__}")
        if isinstance(self.run, bool) or not isinstance(self.run, int) or not 0 <= self.run < 2**64:
            raise ValueError(f"a run id fits in 64 bits, got {self.run!r}")

    @classmethod
    def of(cls, key: str | bytes | None, run: int) -> RunKey:
        """The run key of the swarm key ``key`` (a scenario's ``comms.key``; empty or ``None``: keyless)."""
        secret = key.encode() if isinstance(key, str) else bytes(key or b"")
        return cls(secret, run)


Key = bytes | RunKey | None
"""What ``encode``, ``decode`` and ``Inbox`` take: a secret alone (any run), a :class:`RunKey`, or nothing."""


def authenticated(key: Key) -> bool:
    """Whether frames under ``key`` are tagged: ``False`` for a keyless swarm, open to anyone.

    >>> authenticated(b"k"), authenticated(RunKey(b"", 3)), authenticated(None)
    (True, False, False)
    """
    return bool(_split(key)[0])


def _split(key: Key) -> tuple[bytes, int | None]:
    """``(secret, run)`` of a key; ``run`` is ``None`` when any run will do."""
    if isinstance(key, RunKey):
        return key.secret, key.run
    return (bytes(key) if key else b""), None


@dataclass(frozen=True)
class Frame:
    """One decoded message.

    Attributes:
        kind: what it carries.
        term: the sender's leadership term (0 before any election).
        sender: the sender's robot id.
        seq: the sender's sequence number for this kind.
        stamp: the sender's clock when it sent, seconds (the run's clock).
        payload: the kind-specific bytes.
        run: the run it belongs to (0: the run of the :class:`RunKey` it is encoded with).
        epoch: the sender's stream: drawn at random when the stream starts (a reboot draws anew).
    """

    kind: Kind
    term: int
    sender: int
    seq: int
    stamp: float
    payload: bytes = b""
    run: int = 0
    epoch: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.term < 2**32 or not 0 <= self.seq < 2**32 or not 0 <= self.epoch < 2**32:
            raise ValueError("term, seq and epoch must fit in 32 bits")
        if not 0 <= self.run < 2**64:
            raise ValueError("run must fit in 64 bits")
        if not 0 <= self.sender < 2**16:
            raise ValueError("sender must fit in 16 bits")
        if len(self.payload) > MAX_PAYLOAD:
            raise ValueError(f"payload of {len(self.payload)} bytes exceeds {MAX_PAYLOAD}")
        if not math.isfinite(self.stamp):
            raise ValueError("stamp must be finite")


def _tag(key: bytes, data: bytes) -> bytes:
    return hmac.new(key, data, hashlib.sha256).digest()[:TAG_SIZE]


def encode(frame: Frame, key: Key = None) -> bytes:
    """Serialise a frame, tagged with a truncated HMAC-SHA256 when the key has a secret.

    With a :class:`RunKey` the header carries its run (a frame's run of 0 means
    just that; another run is refused with ``ValueError``).
    """
    secret, run = _split(key)
    if run is None:
        run = frame.run
    elif frame.run not in (0, run):
        raise ValueError(f"a frame of run {frame.run:#x} cannot be sent in run {run:#x}")
    flags = FLAG_TAG if secret else 0
    head = HEADER.pack(
        VERSION,
        int(frame.kind),
        flags,
        run,
        frame.epoch,
        frame.term,
        frame.sender,
        len(frame.payload),
        frame.seq,
        frame.stamp,
    )
    body = head + frame.payload
    return body + _tag(secret, body) if secret else body


def decode(data: bytes, key: Key = None) -> Frame:
    """Parse and, with a secret, authenticate a frame; with a :class:`RunKey`, check its run.

    Without a secret a tag, if present, is not checked (the receiver cannot);
    with one, a frame without a valid tag is refused.

    Raises:
        WireError: for anything that is not a well-formed frame of this
            version, fails authentication, or (with a :class:`RunKey`) is of
            another run. Nothing else.
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise WireError("malformed", f"expected bytes, got {type(data).__name__}")
    data = bytes(data)
    if len(data) < HEADER.size:
        raise WireError("malformed", f"{len(data)} bytes is shorter than the {HEADER.size}-byte header")
    version, kind, flags, run, epoch, term, sender, length, seq, stamp = HEADER.unpack_from(data)
    if version != VERSION:
        raise WireError("malformed", f"version {version}, this is version {VERSION}")
    if flags & ~FLAG_TAG:
        raise WireError("malformed", f"unknown flags {flags:#04x}")
    tagged = bool(flags & FLAG_TAG)
    expected = HEADER.size + length + (TAG_SIZE if tagged else 0)
    if len(data) != expected:
        raise WireError("malformed", f"{len(data)} bytes, the header promises {expected}")
    if data[3] != 0:
        raise WireError("malformed", "non-zero padding byte")
    secret, own_run = _split(key)
    if secret:
        if not tagged:
            raise WireError("unauthenticated", "the swarm has a key, the frame has no tag")
        body = data[:-TAG_SIZE]
        if not hmac.compare_digest(_tag(secret, body), data[-TAG_SIZE:]):
            raise WireError("forged", "its tag does not match its content")
    known = _KINDS.get(kind)
    if known is None:
        raise WireError("malformed", f"unknown kind {kind}")
    kind = known
    if not math.isfinite(stamp):
        raise WireError("malformed", "non-finite stamp")
    if own_run is not None and run != own_run:
        raise WireError("replayed", f"it is of run {run:#x}, this is run {own_run:#x}")
    payload = data[HEADER.size : HEADER.size + length]
    return Frame(kind, term, sender, seq, stamp, payload, run, epoch)


class ReplayGuard:
    """Drops authentic frames that are not newer than what their sender's current stream already sent.

    Per sender it follows one *epoch* (the sender's current stream) and, per
    kind, the highest ``(term, seq)`` seen in it: a frame must exceed it, else
    it is dropped as ``replayed`` (or ``stale_term``, from an older term). A
    frame of another epoch starts the sender's new stream (a reboot) only if it
    is stamped later than everything of the current epoch; the current epoch is
    then retired, and frames of a retired or an earlier-stamped epoch are
    ``replayed``. So a sender's sequence may restart with each new stream.

    >>> guard = ReplayGuard()
    >>> f = Frame(Kind.HEARTBEAT, 2, 1, 5, 0.0)
    >>> guard.accept(f), guard.accept(f), guard.dropped["replayed"]
    (True, False, 1)
    >>> guard.accept(Frame(Kind.HEARTBEAT, 2, 1, 0, 1.0, epoch=8)), guard.accept(f)
    (True, False)
    """

    def __init__(self) -> None:
        self._last: dict[tuple[int, int], tuple[int, int]] = {}  # (sender, kind) → (term, seq), current epoch
        self._epoch: dict[int, tuple[int, float]] = {}  # sender → (current epoch, latest stamp in it)
        self._retired: dict[int, deque[int]] = {}
        self.dropped: Counter[str] = Counter()

    def accept(self, frame: Frame) -> bool:
        """Whether ``frame`` is new; remembers it if so."""
        sender = frame.sender
        current = self._epoch.get(sender)
        if current is not None and frame.epoch != current[0]:
            if frame.stamp <= current[1] or frame.epoch in self._retired.get(sender, ()):
                self.dropped["replayed"] += 1  # an earlier stream of the sender's
                return False
            self._retire(sender, current[0])
            current = None
        key = (sender, int(frame.kind))
        last = self._last.get(key)
        if last is not None and (frame.term, frame.seq) <= last:
            self.dropped["stale_term" if frame.term < last[0] else "replayed"] += 1
            return False
        self._last[key] = (frame.term, frame.seq)
        latest = frame.stamp if current is None else max(current[1], frame.stamp)
        self._epoch[sender] = (frame.epoch, latest)
        return True

    def _retire(self, sender: int, epoch: int) -> None:
        retired = self._retired.setdefault(sender, deque(maxlen=RETIRED_EPOCHS))
        retired.append(epoch)
        for kind in Kind:
            self._last.pop((sender, int(kind)), None)


class Inbox:
    """Decode, authenticate and de-duplicate raw payloads, counting every drop by reason.

    Args:
        key: the swarm's key (a :class:`RunKey` also refuses other runs' frames).
        sender_of: who the key a message came on says sent it (``comms.keys.sender``);
            a frame whose header names anyone else is dropped as ``wrong_sender``
            (checked when :meth:`accept` is given the key).

    ``inbox.dropped`` counts ``malformed``, ``unauthenticated``, ``forged``,
    ``replayed``, ``stale_term`` and ``wrong_sender``.
    """

    def __init__(self, key: Key = None, sender_of: Callable[[str], int | None] | None = None) -> None:
        self.key = key
        self.sender_of = sender_of
        self.guard = ReplayGuard()
        self.dropped: Counter[str] = self.guard.dropped

    def accept(self, data: bytes, topic: str | None = None) -> Frame | None:
        """The frame in ``data`` (which came on key ``topic``) if it is well-formed, authentic and new."""
        try:
            frame = decode(data, self.key)
        except WireError as exc:
            self.dropped[exc.reason] += 1
            return None
        if topic is not None and self.sender_of is not None and self.sender_of(topic) != frame.sender:
            self.dropped["wrong_sender"] += 1
            return None
        return frame if self.guard.accept(frame) else None


def layout_table() -> str:
    """The header layout as the Markdown table ``docs/wire.md`` quotes (a test compares them)."""
    rows = [
        ("0", "1", "u8", "version", f"{VERSION}"),
        ("1", "1", "u8", "kind", "see Kind"),
        ("2", "1", "u8", "flags", "bit 0: a tag follows the payload"),
        ("3", "1", "u8", "padding", "0"),
        ("4", "8", "u64", "run", "the run's id"),
        ("12", "4", "u32", "epoch", "the sender's stream"),
        ("16", "4", "u32", "term", "leadership term"),
        ("20", "2", "u16", "sender", "robot id"),
        ("22", "2", "u16", "length", "payload bytes"),
        ("24", "4", "u32", "seq", "per sender, epoch and kind"),
        ("28", "8", "f64", "stamp", "seconds"),
        ("36", "length", "bytes", "payload", "kind-specific"),
        ("36 + length", f"{TAG_SIZE}", "bytes", "tag", "HMAC-SHA256(key, bytes 0 .. 35 + length)[:16]"),
    ]
    lines = ["| offset | size | type | field | value |", "|---|---|---|---|---|"]
    lines += [f"| {' | '.join(row)} |" for row in rows]
    return "\n".join(lines)
