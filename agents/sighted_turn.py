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
translation is the correction's), over the last :data:`TURN_TRAVEL` of the
leader's path.

>>> import numpy as np
>>> fit, turn, angle = SightedTurn(), None, 0.02
>>> c, s = np.cos(angle), np.sin(angle)
>>> for k in range(100):  # the leader 4 m ahead, seen turned by 0.02 rad, going round a 10 m bend
...     a = 0.01 * k
...     where = np.array([[10 * np.sin(a), 10 - 10 * np.cos(a)]])
...     seen = where @ np.array([[c, s], [-s, c]]) + [0.3, -0.1]
...     turn = fit.fit(where[0], seen, where, np.zeros((1, 2)))
>>> round(turn, 6)
0.02
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

TURN_TRAVEL = 10.0
"""m: how far back along the leader's path the sightings fit the turn, older ones fading as the
leader travels on (a gyro's drift and a turn's scale error change it over metres, not seconds)."""

TURN_SPREAD = 2.0
"""m²: the sightings fit a turn once their expected places spread this much about their mean
(mean square): before, over a few metres of a straight path, the turn is left as it was."""


class SightedTurn:
    """One follower's fit of the turn between where it expects the robots it sees and where it sees
    them (see the module docstring)."""

    def __init__(self) -> None:
        # Per slot seen, in the order first seen: the slot (formation frame) and its weighted sums
        # w, Σa, Σb, Σ b·aᵀ (row-major), one row each.
        self._slots = np.zeros((0, 2))
        self._sums = np.zeros((0, 9))
        self._at: NDArray[np.float64] | None = None  # the stream's position at the last fit

    def fit(
        self,
        ahead: NDArray[np.float64],
        seen: NDArray[np.float64],
        expected: NDArray[np.float64],
        slots: NDArray[np.float64],
    ) -> float | None:
        """Take one cycle's sightings: robots in ``slots`` (``(m, 2)``, the formation's frame) seen at
        ``seen`` and expected at ``expected`` (``(m, 2)`` each, the follower's frame), the stream at
        ``ahead``; the turn that takes the expected tracks onto the seen ones, rad (``None`` while
        the tracks spread less than :data:`TURN_SPREAD`).

        The sums are whole arrays, a row per slot in the order the slots were first seen (every
        row's weight at least 1e-3: a row fading below is dropped); the sums over the rows are
        added up from zero in that order (``np.add.accumulate``, which adds row after row), as the
        sums were when they were kept slot by slot.
        """
        at, self._at = self._at, ahead.copy()
        if at is not None:
            self._sums *= math.exp(-math.hypot(*(ahead - at)) / TURN_TRAVEL)
            kept = self._sums[:, 0] >= 1e-3  # else a robot no longer seen (or a slot a plan has moved on)
            if not kept.all():
                self._slots, self._sums = self._slots[kept], self._sums[kept]
        slots = np.asarray(slots, dtype=np.float64).reshape(-1, 2)
        rows = self._rows(slots)
        a, b = np.asarray(seen, dtype=np.float64), np.asarray(expected, dtype=np.float64)
        terms = np.empty((len(a), 9))  # w, a, b, b·aᵀ row-major
        terms[:, 0] = 1.0
        terms[:, 1:3], terms[:, 3:5] = a, b
        terms[:, 5:] = (b[:, :, None] * a[:, None, :]).reshape(-1, 4)
        np.add.at(self._sums, rows, terms)  # in the sightings' order, should a slot come twice
        sums = self._sums
        # Per track w (b − b̄)(a − ā)ᵀ = Σ b·aᵀ − Σb·Σaᵀ / w, row-major, and w; over the tracks from zero
        tracks = np.zeros((len(sums) + 1, 5))
        tracks[1:, :4] = sums[:, 5:] - (sums[:, 3:5, None] * sums[:, None, 1:3]).reshape(-1, 4) / sums[:, :1]
        tracks[1:, 4] = sums[:, 0]
        h0, h1, h2, h3, weight = np.add.accumulate(tracks, axis=0)[-1]
        if weight > 0 and h0 + h3 > TURN_SPREAD * weight:
            return math.atan2(h1 - h2, h0 + h3)
        return None

    def _rows(self, slots: NDArray[np.float64]) -> NDArray[np.int64]:
        """The row of each of ``slots`` (``(m, 2)``), a new zero row added for a slot not seen before
        (in the order of ``slots``; once, should it come twice)."""
        if not len(slots):
            return np.zeros(0, dtype=np.int64)
        same = self._same(slots)
        new = np.flatnonzero(~same.any(axis=1))
        if new.size:  # rare: a robot seen for the first time, or again after a while
            for k in new.tolist():
                if not self._same(slots[k : k + 1]).any():
                    self._slots = np.vstack([self._slots, slots[k]])
                    self._sums = np.vstack([self._sums, np.zeros(9)])
            same = self._same(slots)
        return np.argmax(same, axis=1)

    def _same(self, slots: NDArray[np.float64]) -> NDArray[np.bool_]:
        """``(m, k)``: whether each of ``slots`` is each slot of the rows (equal as floats: 0.0 is −0.0)."""
        known = self._slots
        return (slots[:, None, 0] == known[None, :, 0]) & (slots[:, None, 1] == known[None, :, 1])
