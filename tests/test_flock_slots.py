"""The followers' slots (agents.stream_kernels.slots) against the numpy they replaced, bit for bit."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agents import stream_kernels

FINITE = st.floats(-1e4, 1e4, allow_nan=False, width=64)
ANGLE = st.one_of(st.just(0.0), st.floats(-7.0, 7.0, allow_nan=False, width=64))


def turned(x: np.ndarray, y: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Rows ``(x, y)`` turned by ``(c, s)``, column by column: ``(c·x − s·y, s·x + c·y)``."""
    return np.column_stack([c * x - s * y, s * x + c * y])


def reference(position, last, moved, heading, turn, relative, offset, start, correction):
    """The flock's slots as numpy wrote them: the slot relative to the leader's turned by the
    stream's heading and the row's turn, less the offset, at the leader's position, turned into
    the robot's frame, at its start, plus its correction (first turned with the leader's step)."""
    c0, s0 = np.cos(start[:, 2]), np.sin(start[:, 2])
    correction = correction.copy()
    if moved and np.count_nonzero(turn):
        d = position - last
        step = turned(np.full(len(turn), d[0]), np.full(len(turn), d[1]), c0, s0)
        correction += turned(step[:, 0], step[:, 1], np.cos(turn), np.sin(turn)) - step
    angle = heading + turn
    offsets = turned(relative[:, 0], relative[:, 1], np.cos(angle), np.sin(angle)) - offset
    place = position + offsets
    return start[:, :2] + turned(place[:, 0], place[:, 1], c0, s0) + correction, correction


@settings(max_examples=300, deadline=None)
@given(
    st.integers(1, 9).flatmap(
        lambda k: st.tuples(
            arrays(np.float64, (2,), elements=FINITE),
            arrays(np.float64, (2,), elements=FINITE),
            st.booleans(),
            ANGLE,
            arrays(np.float64, (k,), elements=ANGLE),
            arrays(np.float64, (k, 2), elements=FINITE),
            arrays(np.float64, (k, 2), elements=FINITE),
            arrays(np.float64, (k, 3), elements=FINITE),
            arrays(np.float64, (k, 2), elements=FINITE),
        )
    )
)
def test_the_compiled_slots_are_the_numpy_slots_bit_for_bit(case):
    position, last, moved, heading, turn, relative, offset, start, correction = case
    want_slot, want_correction = reference(
        position, last, moved, heading, turn, relative, offset, start, correction
    )
    slot = np.empty((len(turn), 2))
    got_correction = correction.copy()
    stream_kernels.slots(
        *position,
        *last,
        moved,
        heading,
        turn,
        relative,
        offset,
        start,
        np.cos(start[:, 2]),
        np.sin(start[:, 2]),
        got_correction,
        slot,
    )
    assert slot.tobytes() == want_slot.tobytes()
    assert got_correction.tobytes() == want_correction.tobytes()
