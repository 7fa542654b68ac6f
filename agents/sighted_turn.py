"""How far a follower's view of the formation is turned, fitted from the tracks of what it sees.

A follower places its slot from two headings that drift: the leader's estimate
of its own (the stream's coordinates turn with it) and the follower's own
gyro (its odometry frame turns with it). The range-and-bearing correction
(:meth:`agents.flock.FollowerFlock.see`) moves the slot by where the robots it
sees are against where the stream puts them, a translation: to the sensor a
robot is a point, so one sighting says nothing of a turn. Its track does: the
leader's path as the stream has it, turned into this robot's frame, against
the same path as this robot sees it differs by exactly the turn between the
two headings' errors. The fit is the rotation that best takes the one track
onto the other (Procrustes, each robot's track about its own mean; the
translation is the correction's), over the last
:data:`agents.sighting_kernels.TURN_TRAVEL` of the leader's path.

Each slot seen keeps weighted sums of its track (its weight, Σ seen, Σ expected, Σ expected·seenᵀ),
fading as the leader travels on; the fit is one compiled loop
(:func:`agents.sighting_kernels.fit_turn`), run for every robot of a flock in the pass that
takes their sightings. The order of its additions is that of the numpy code it replaced, which
gave the same bits as the sums kept slot by slot in a dict: slots in the order first seen,
sightings added in their order.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

SUMS = 9
"""A slot's sums: its weight w, Σa, Σb and Σ b·aᵀ row-major (a seen, b expected)."""


class SightedTurns:
    """The turn fits of a flock's robots, a row each, as the compiled fit updates them.

    Args:
        rows: how many robots.
        capacity: how many slots each row has room for to start with (:meth:`reserve` grows it).

    Attributes:
        known: ``(rows, capacity, 2)`` each row's slots seen, in the order first seen.
        sums: ``(rows, capacity, 9)`` their sums (:data:`SUMS`).
        count: ``(rows,)`` how many of them are in use.
        at: ``(rows, 2)`` where the stream was at each row's last fit (NaN before the first).
    """

    def __init__(self, rows: int, capacity: int = 8) -> None:
        self.known = np.zeros((rows, capacity, 2))
        self.sums = np.zeros((rows, capacity, SUMS))
        self.count = np.zeros(rows, dtype=np.int64)
        self.at = np.full((rows, 2), np.nan)

    def reserve(self, rows: NDArray[np.int64], sightings: NDArray[np.int64]) -> None:
        """Room for ``sightings`` (``(q,)``) more slots in each of ``rows`` (``(q,)``, distinct): each
        might be a slot seen for the first time. Grows every row's room (doubling it at least)."""
        capacity = self.known.shape[1]
        need = int((self.count[rows] + sightings).max(initial=0))
        if need <= capacity:
            return
        grown = max(need, 2 * capacity)
        for name in ("known", "sums"):
            old = getattr(self, name)
            new = np.zeros((old.shape[0], grown, old.shape[2]))
            new[:, :capacity] = old
            setattr(self, name, new)

    def travel(self, rows: NDArray[np.int64], ahead: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(q,)`` how far the stream has gone from each of ``rows``' last fit to ``ahead`` (``(q, 2)``),
        m (NaN before a row's first fit): what fades its sums.

        ``math.hypot``, CPython's own, as the fit was written; the C library's (numpy's, numba's)
        differs from it in the last bit once in some 160 calls, which the fade would carry into
        the turn.
        """
        return np.array([math.hypot(dx, dy) for dx, dy in (ahead - self.at[rows]).tolist()], dtype=np.float64)
