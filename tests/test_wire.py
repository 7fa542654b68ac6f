"""The wire format: round trips, fuzzing, authentication, replays, and the document."""

import contextlib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from comms.wire import (
    HEADER,
    TAG_SIZE,
    Frame,
    Inbox,
    Kind,
    ReplayGuard,
    WireError,
    decode,
    encode,
    layout_table,
)

KEY = b"swarm secret"
frames = st.builds(
    Frame,
    kind=st.sampled_from(list(Kind)),
    term=st.integers(0, 2**32 - 1),
    sender=st.integers(0, 2**16 - 1),
    seq=st.integers(0, 2**32 - 1),
    stamp=st.floats(allow_nan=False, allow_infinity=False),
    payload=st.binary(max_size=300),
)


@given(frames, st.sampled_from([None, KEY]))
def test_round_trip(frame, key):
    data = encode(frame, key)
    assert len(data) == HEADER.size + len(frame.payload) + (TAG_SIZE if key else 0)
    assert decode(data, key) == frame


def only_wire_errors(data, key):
    with contextlib.suppress(WireError):  # anything else propagates and fails the test
        decode(data, key)


@settings(max_examples=500)
@given(st.binary(max_size=400), st.sampled_from([None, KEY]))
def test_random_bytes_raise_only_wire_errors(data, key):
    only_wire_errors(data, key)


@settings(max_examples=300)
@given(frames, st.sampled_from([None, KEY]), st.data())
def test_truncations_raise_wire_errors(frame, key, data):
    raw = encode(frame, key)
    cut = data.draw(st.integers(0, len(raw) - 1))
    with pytest.raises(WireError):
        decode(raw[:cut], key)


@settings(max_examples=300)
@given(frames, st.data())
def test_bit_flips_never_pass_authentication(frame, data):
    raw = bytearray(encode(frame, KEY))
    bit = data.draw(st.integers(0, len(raw) * 8 - 1))
    raw[bit // 8] ^= 1 << (bit % 8)
    with pytest.raises(WireError):
        decode(bytes(raw), KEY)
    only_wire_errors(bytes(raw), None)  # without a key a flip may decode, but never crash


def test_authentication_reasons():
    frame = Frame(Kind.VOTE, 4, 2, 9, 1.0, b"yes")
    with pytest.raises(WireError) as info:
        decode(encode(frame), KEY)
    assert info.value.reason == "unauthenticated"
    with pytest.raises(WireError) as info:
        decode(encode(frame, b"another key"), KEY)
    assert info.value.reason == "forged"
    with pytest.raises(WireError) as info:
        decode(b"\x02" + encode(frame)[1:])
    assert info.value.reason == "malformed"
    assert isinstance(info.value, ValueError)


def test_inbox_drops_and_counts_forged_and_replayed():
    inbox = Inbox(KEY)
    good = encode(Frame(Kind.HEARTBEAT, 3, 1, 10, 0.0), KEY)
    assert inbox.accept(good) is not None
    assert inbox.accept(good) is None  # replayed
    assert inbox.accept(encode(Frame(Kind.HEARTBEAT, 2, 1, 99, 0.0), KEY)) is None  # older term
    assert inbox.accept(encode(Frame(Kind.HEARTBEAT, 3, 1, 11, 0.0), b"attacker")) is None  # forged
    assert inbox.accept(encode(Frame(Kind.HEARTBEAT, 3, 1, 12, 0.0))) is None  # untagged
    assert inbox.accept(b"junk") is None
    assert (
        inbox.accept(encode(Frame(Kind.HEARTBEAT, 4, 1, 0, 0.0), KEY)) is not None
    )  # new term, seq restarts
    assert dict(inbox.dropped) == {
        "replayed": 1,
        "stale_term": 1,
        "forged": 1,
        "unauthenticated": 1,
        "malformed": 1,
    }


def test_replay_guard_is_per_sender_and_kind():
    guard = ReplayGuard()
    assert guard.accept(Frame(Kind.SYMBOLS, 1, 1, 5, 0.0))
    assert guard.accept(Frame(Kind.HEARTBEAT, 1, 1, 1, 0.0))
    assert guard.accept(Frame(Kind.SYMBOLS, 1, 2, 1, 0.0))
    assert not guard.accept(Frame(Kind.SYMBOLS, 1, 1, 4, 0.0))


def test_the_document_matches_the_code():
    doc = (Path(__file__).resolve().parent.parent / "docs" / "wire.md").read_text()
    assert layout_table() in doc
    for kind in Kind:
        assert f"| {kind.name} | {kind.value} |" in doc
    assert HEADER.size == 24
