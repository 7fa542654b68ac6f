"""The flock's rotations, written on whole rows, against the column-by-column form they replaced."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agents.flock import _rotate, _rotation

FINITE = st.floats(-1e6, 1e6, allow_nan=False, width=64)


def reference(v: np.ndarray, c, s) -> np.ndarray:
    """Rows of ``v`` turned by ``(c, s)``, column by column: ``(c·x − s·y, s·x + c·y)``."""
    out = np.empty(v.shape)
    out[..., 0] = c * v[..., 0] - s * v[..., 1]
    out[..., 1] = s * v[..., 0] + c * v[..., 1]
    return out


@settings(max_examples=300, deadline=None)
@given(
    st.integers(1, 12).flatmap(
        lambda k: st.tuples(
            arrays(np.float64, (k, 2), elements=FINITE), arrays(np.float64, (k,), elements=FINITE)
        )
    )
)
def test_a_rotation_per_row_is_the_column_form_bit_for_bit(case):
    v, angle = case
    c, s = np.cos(angle), np.sin(angle)
    assert _rotate(v, _rotation(c, s)).tobytes() == reference(v, c, s).tobytes()


@settings(max_examples=300, deadline=None)
@given(arrays(np.float64, (5, 2), elements=FINITE), FINITE)
def test_one_angle_turns_every_row_as_the_column_form(v, angle):
    assert _rotate(v, _rotation(math.cos(angle), math.sin(angle))).tobytes() == (
        reference(v, math.cos(angle), math.sin(angle)).tobytes()
    )
    broadcast = np.broadcast_to(v[0], v.shape)  # a keyframe's velocity, the same for every robot
    assert _rotate(broadcast, _rotation(math.cos(angle), math.sin(angle))).tobytes() == (
        reference(broadcast, math.cos(angle), math.sin(angle)).tobytes()
    )
