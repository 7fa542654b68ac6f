"""The compiled loops of the leader's stream: the eight-star encoder of :mod:`agents.eightstar`, the
velocity Verlet integrator of :mod:`agents.reconstruct` that rebuilds the stream, and the followers'
slots on it (:func:`slots`, :class:`agents.flock.FollowerFlock`'s every sample).

Each relation has one definition here, a plain loop over samples: a batch (an offline analysis, a
whole recording) runs it over every row at once, a live robot over one preallocated row per
sample (a leader encodes and integrates each IMU sample as it comes, where numpy's cost per call
would be most of the work). Kept apart from the codec and the integrator so that
importing the brains (a scenario, a command's parser) does not load numba: the codec imports this
module when it first encodes, a stream when it is built. Written as on paper, each expression in
the order of operations of the numpy code it replaced (whose copy the tests keep as the
reference); no ``fastmath`` (no reassociation, no fused multiply-add), so the bits do not depend on
how many rows a call covers. ``hypot`` comes from the C library, as numpy's own does.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.types import boolean, float64, int64, void
from numpy.typing import ArrayLike

IN_ROWS = types.Array(float64, 2, "A", readonly=True)
"""An ``(m, 2)`` input: read only, so a caller's read-only or broadcast array goes in as it is."""
IN_VECTOR = types.Array(float64, 1, "A", readonly=True)

# The encoder's feedback state (StarEncoder): the residual carried into the next sample, and the
# weight the next residual is carried at (a half for the first, see StarCodec.feedback_bound).
RESIDUAL_X, RESIDUAL_Y, CARRY = 0, 1, 2
FEEDBACK = 3

# A Verlet stream's state (VerletStream): the time of the last sample (NaN before the first), the
# position and velocity then, and that sample's acceleration (the next interval's first half kick).
T, PX, PY, VX, VY, AX, AY = 0, 1, 2, 3, 4, 5, 6
STATE = 7
POSITION, VELOCITY, ACCEL = slice(PX, PY + 1), slice(VX, VY + 1), slice(AX, AY + 1)


@njit(cache=True)
def _quantise(ax: float, ay: float, basis: np.ndarray, step: float, levels: int) -> tuple[int, float, int]:
    """One sample's symbol ``(direction, magnitude, level)``: the first largest projection on the
    basis, its magnitude rounded half to even to a level of ``step`` (``step`` 0: kept as it is,
    level 0)."""
    best, direction = ax * basis[0, 0] + ay * basis[0, 1], 0
    for k in range(1, basis.shape[0]):
        projection = ax * basis[k, 0] + ay * basis[k, 1]
        if projection > best:
            best, direction = projection, k
    if step == 0.0:
        return direction, best, 0
    level = int(min(max(np.rint(best / step), 0.0), levels))
    return direction, level * step, level


@njit(
    int64(IN_ROWS, IN_ROWS, float64, int64, boolean, float64, float64[:], int64[:], float64[:], int64[:]),
    cache=True,
)
def encode(
    samples: np.ndarray,
    basis: np.ndarray,
    step: float,
    levels: int,
    feedback: bool,
    radius: float,
    state: np.ndarray,
    direction: np.ndarray,
    magnitude: np.ndarray,
    level: np.ndarray,
) -> int:
    """Encode each row of ``samples`` into ``direction``, ``magnitude`` and ``level`` (quantum
    ``step``, largest code ``levels``; ``step`` 0 for float magnitudes).

    With ``feedback`` each sample is first clipped to ``radius`` (the shaping radius) and the
    residual of ``state`` added; what its symbol fails to express, times the state's carry weight,
    becomes the residual for the next, and the weight becomes 1. Without it ``state`` is left alone.

    Returns:
        The index of the first row that is not two finite numbers (it and those after are left
        unencoded, the state as it was before it), or -1.
    """
    for i in range(samples.shape[0]):
        ax, ay = samples[i, 0], samples[i, 1]
        if not (math.isfinite(ax) and math.isfinite(ay)):
            return i
        if feedback:
            norm = math.hypot(ax, ay)
            if norm > radius:  # clipped to the shaping radius, where feedback never overloads
                shrink = radius / norm
                ax, ay = ax * shrink, ay * shrink
            ax, ay = ax + state[RESIDUAL_X], ay + state[RESIDUAL_Y]
        d, m, lv = _quantise(ax, ay, basis, step, levels)
        direction[i], magnitude[i], level[i] = d, m, lv
        if feedback:
            carry = state[CARRY]
            state[RESIDUAL_X] = (ax - m * basis[d, 0]) * carry
            state[RESIDUAL_Y] = (ay - m * basis[d, 1]) * carry
            state[CARRY] = 1.0
    return -1


@njit(int64(float64[:], IN_VECTOR, IN_ROWS, float64[:, :], float64[:, :]), cache=True)
def verlet(
    state: np.ndarray, t: np.ndarray, accel: np.ndarray, position: np.ndarray, velocity: np.ndarray
) -> int:
    """Advance ``state`` through the samples ``accel`` taken at times ``t`` by velocity Verlet; write
    the position and velocity at each sample into ``position`` and ``velocity``.

    For each interval ``h`` since the last sample: ``v_half = v + a_last·h/2``,
    ``x += v_half·h``, ``v = v_half + a·h/2``. The first sample of a fresh state (time NaN) only
    sets the time and the acceleration.

    Returns:
        The index of the first sample that does not come after the one before it (it and those
        after are left out, the state as it was before it), or -1.
    """
    for k in range(t.shape[0]):
        ax, ay = accel[k, 0], accel[k, 1]
        if not math.isnan(state[T]):
            h = t[k] - state[T]
            if not h > 0:
                return k
            half = h * 0.5
            vx, vy = state[VX] + state[AX] * half, state[VY] + state[AY] * half  # the half kick
            state[PX], state[PY] = state[PX] + vx * h, state[PY] + vy * h
            state[VX], state[VY] = vx + ax * half, vy + ay * half
        state[T], state[AX], state[AY] = t[k], ax, ay
        position[k, 0], position[k, 1] = state[PX], state[PY]
        velocity[k, 0], velocity[k, 1] = state[VX], state[VY]
    return -1


@njit(
    void(
        *(float64, float64, float64, float64, boolean, float64),  # the stream now and before, heading
        *(float64[:], IN_ROWS, float64[:, :], float64[:, :], float64[:], float64[:]),  # the rows' frames
        *(float64[:, :], float64[:, :]),  # the corrections (updated), the slots (written)
    ),
    cache=True,
)
def slots(
    px: float,
    py: float,
    last_x: float,
    last_y: float,
    moved: bool,
    heading: float,
    turn: np.ndarray,
    relative: np.ndarray,
    offset: np.ndarray,
    start: np.ndarray,
    own_cos: np.ndarray,
    own_sin: np.ndarray,
    correction: np.ndarray,
    out: np.ndarray,
) -> None:
    """Every follower's slot, in its own odometry frame, with the leader at ``(px, py)`` in stream
    coordinates and the stream heading ``heading``: written into ``out``.

    Row ``i``'s slot relative to the leader's, ``relative[i]``, turns by the stream's heading plus
    the row's own ``turn[i]`` (what its sightings say the stream's heading misses); less its offset
    ``offset[i]`` and added to the leader's position it is the robot's place in stream coordinates,
    which turns into its odometry frame by its start heading (``own_cos[i]``, ``own_sin[i]``) and
    moves to its start ``start[i, :2]``, plus its correction. If the leader ``moved`` from
    ``(last_x, last_y)`` and any row turns, each row's correction first turns that step by its turn
    as well (the correction would otherwise chase the turned path over its time constant). Each
    rotation is ``(c·x − s·y, c·y + s·x)``.
    """
    k = turn.shape[0]
    turning = False
    for i in range(k):
        turning = turning or turn[i] != 0.0
    dx, dy = px - last_x, py - last_y
    for i in range(k):
        c, s = own_cos[i], own_sin[i]
        if moved and turning:
            step_x, step_y = c * dx - s * dy, c * dy + s * dx
            ct, st = math.cos(turn[i]), math.sin(turn[i])
            correction[i, 0] += (ct * step_x - st * step_y) - step_x
            correction[i, 1] += (ct * step_y + st * step_x) - step_y
        angle = heading + turn[i]
        ch, sh = math.cos(angle), math.sin(angle)
        rx, ry = relative[i, 0], relative[i, 1]
        qx = px + ((ch * rx - sh * ry) - offset[i, 0])
        qy = py + ((ch * ry + sh * rx) - offset[i, 1])
        out[i, 0] = (start[i, 0] + (c * qx - s * qy)) + correction[i, 0]
        out[i, 1] = (start[i, 1] + (c * qy + s * qx)) + correction[i, 1]


def feedback_state() -> np.ndarray:
    """The encoder's feedback state before its first sample: no residual, the first carried at
    half weight (see :meth:`agents.eightstar.StarCodec.feedback_bound`)."""
    state = np.zeros(FEEDBACK)
    state[CARRY] = 0.5
    return state


def fresh_stream(v0: ArrayLike, p0: ArrayLike) -> np.ndarray:
    """A Verlet stream's state before its first sample: no time yet, at ``p0`` with ``v0``, no
    acceleration.

    Raises:
        ValueError: unless ``v0`` and ``p0`` are two numbers each.
    """
    state = np.zeros(STATE)
    state[T] = math.nan
    state[POSITION] = np.reshape(np.asarray(p0, dtype=np.float64), 2)
    state[VELOCITY] = np.reshape(np.asarray(v0, dtype=np.float64), 2)
    return state
