"""Constants for arithmetic on small arrays, as 0-d arrays rather than Python floats.

numpy 2 promotes a Python float operand by its value (NEP 50), which costs about
half a microsecond a call: a third of an operation on arrays of ten robots. A
0-d array of the same value gives the same result (same dtype, same rounding)
without that cost. They are for code that runs every step; elsewhere a literal
reads better. A float64 0-d array would turn float32 arrays into float64, hence
the float32 ones. All are read-only: they are shared.
"""

from __future__ import annotations

import numpy as np


def _constant(value: complex, dtype: type = np.float64) -> np.ndarray:
    out = np.array(value, dtype=dtype)
    out.setflags(write=False)
    return out


MINUS_ONE, ZERO, HALF, ONE = (_constant(v) for v in (-1.0, 0.0, 0.5, 1.0))
MINUS_I = _constant(-1j, np.complex128)
MINUS_ONE32, ZERO32, ONE32 = (_constant(v, np.float32) for v in (-1.0, 0.0, 1.0))
