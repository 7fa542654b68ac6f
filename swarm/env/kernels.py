"""The environment's observations, compiled: one loop over the robots, each robot's row as on paper.

An observation is a few dozen numbers per robot (its motion, its slot, its path window and its
neighbours, turned into its own frame and scaled; then its flags), which whole-array numpy built
in some thirty calls of a microsecond or two each on arrays of ten: most of what an observation
cost. Here one compiled call writes every row, with :mod:`swarm.sim.kernels`' rules (no
``fastmath``, ``sin`` and ``cos`` from the C library): a vector ``(x, y)`` turned by a heading
``θ`` and scaled by ``f`` is ``(x·cf + y·sf, y·cf − x·sf)`` with ``cf = cos θ·f`` and
``sf = sin θ·f``, what the complex product ``(x + iy)·(e^{−iθ}·f)`` of the numpy code gives.

Not bit for bit that code, and on purpose: numpy multiplies complex numbers with fused
multiply-adds where the CPU has them (``X86_V3`` on the development machine, where a quarter of
its products differ from the plain formula in the last bit), so its observations depended on
the CPU, and these do not. The two agree to the float32 bit except in the last bits of a
cancellation (a robot's sideways speed, zero but for some 1e-17); the test holds them to one
float32 unit and 1e-15 (tests/test_env_kernel.py).

Explicit signatures: compiled when the module is first imported (by the first environment's
observer), then cached beside it (``cache=True``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.types import boolean, float64, void

ROWS = types.Array(float64, 2, "A", readonly=True)
"""An ``(n, k)`` input, any layout, read only: an environment's live arrays go in as they are."""
PATHS = types.Array(float64, 3, "A", readonly=True)
FLAGS = types.Array(boolean, 1, "A", readonly=True)
COLUMN = types.Array(float64, 1, "A", readonly=True)


@njit(cache=True)
def _clipped(x: float) -> float:
    """``x`` into ``[−1, 1]``, as ``np.clip`` does (a NaN stays a NaN)."""
    if x < -1.0:
        return -1.0
    if x > 1.0:
        return 1.0
    return x


@njit(
    void(
        *(
            ROWS,
            ROWS,
            ROWS,
            ROWS,
            PATHS,
            COLUMN,
        ),  # own pose and velocity, slot, its velocity, path, true heading
        *(PATHS, boolean, types.Array(boolean, 2, "A", readonly=True)),  # neighbours, in body frame?, present
        *(FLAGS, FLAGS, FLAGS, FLAGS),  # leader, controlled, alive, Ackermann
        *(
            COLUMN,
            COLUMN,
            float64,
            types.Array(types.float32, 2, "C"),
        ),  # 1/top speed, 1/top yaw rate, 1/distance
    ),
    cache=True,
)
def observe(
    pose: np.ndarray,
    velocity: np.ndarray,
    slot: np.ndarray,
    slot_velocity: np.ndarray,
    path: np.ndarray,
    facing: np.ndarray,
    near: np.ndarray,
    near_in_body: bool,
    present: np.ndarray,
    is_leader: np.ndarray,
    is_controlled: np.ndarray,
    is_alive: np.ndarray,
    is_ackermann: np.ndarray,
    inverse_speed: np.ndarray,
    inverse_yaw: np.ndarray,
    inverse_distance: float,
    out: np.ndarray,
) -> None:
    """Every robot's observation into row ``i`` of ``out`` (:func:`swarm.env.spaces.observation_fields`).

    From robot ``i``'s own pose (``pose``, ``velocity``: its odometry's), in its own frame: its
    velocity over its top speed, its slot and the path window relative to it over the distance
    scale, its slot's velocity over its top speed. Its neighbours ``near[i]`` (``(k, 2)``, nearest
    first; ``out`` has room for at least ``k``, the rest left zero): sightings already in its body
    frame (``near_in_body``), else offsets in the world turned by its true heading ``facing[i]``,
    over the distance scale; ``present[i]`` says which are there (with ``near_in_body``; else all
    ``k`` are). Then its yaw rate over its fastest turn, its heading's cosine and sine, its flags.
    Everything clipped to ``[−1, 1]``.
    """
    n, window, k = pose.shape[0], path.shape[1], near.shape[1]
    # Two numbers a vector (velocity, slot, slot velocity, the window's, the neighbours'), seven
    # scalars, a flag a neighbour.
    neighbours = (out.shape[1] - 13 - 2 * window) // 3
    vectors = 3 + window + neighbours
    for i in range(n):
        x, y, heading = pose[i, 0], pose[i, 1], pose[i, 2]
        c, s = math.cos(heading), math.sin(heading)
        cv, sv = c * inverse_speed[i], s * inverse_speed[i]
        cd, sd = c * inverse_distance, s * inverse_distance
        row = out[i]
        for col in range(out.shape[1]):
            row[col] = 0.0
        vx, vy = velocity[i, 0], velocity[i, 1]
        row[0], row[1] = _clipped(vx * cv + vy * sv), _clipped(vy * cv - vx * sv)
        dx, dy = slot[i, 0] - x, slot[i, 1] - y
        row[2], row[3] = _clipped(dx * cd + dy * sd), _clipped(dy * cd - dx * sd)
        vx, vy = slot_velocity[i, 0], slot_velocity[i, 1]
        row[4], row[5] = _clipped(vx * cv + vy * sv), _clipped(vy * cv - vx * sv)
        for w in range(window):
            dx, dy = path[i, w, 0] - x, path[i, w, 1] - y
            row[6 + 2 * w] = _clipped(dx * cd + dy * sd)
            row[7 + 2 * w] = _clipped(dy * cd - dx * sd)
        first = 6 + 2 * window
        if near_in_body:
            for j in range(k):
                row[first + 2 * j] = _clipped(near[i, j, 0] * inverse_distance)
                row[first + 2 * j + 1] = _clipped(near[i, j, 1] * inverse_distance)
        else:
            ct, st = math.cos(facing[i]) * inverse_distance, math.sin(facing[i]) * inverse_distance
            for j in range(k):
                dx, dy = near[i, j, 0], near[i, j, 1]
                row[first + 2 * j] = _clipped(dx * ct + dy * st)
                row[first + 2 * j + 1] = _clipped(dy * ct - dx * st)
        scalars = 2 * vectors
        row[scalars] = _clipped(velocity[i, 2] * inverse_yaw[i])
        row[scalars + 1], row[scalars + 2] = c, s
        row[scalars + 3] = 1.0 if is_leader[i] else 0.0
        row[scalars + 4] = 1.0 if is_controlled[i] else 0.0
        row[scalars + 5] = 1.0 if is_alive[i] else 0.0
        row[scalars + 6] = 1.0 if is_ackermann[i] else 0.0
        for j in range(min(k, neighbours)):
            there = present[i, j] if near_in_body else True
            row[scalars + 7 + j] = 1.0 if there else 0.0
