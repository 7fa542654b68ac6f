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
        self._sums: dict[tuple[float, float], NDArray[np.float64]] = {}  # per slot seen: weighted sums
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
        the tracks spread less than :data:`TURN_SPREAD`)."""
        at, self._at = self._at, ahead.copy()
        sums = self._sums
        if at is not None:
            fade = math.exp(-math.hypot(*(ahead - at)) / TURN_TRAVEL)
            for key in list(sums):
                sums[key] *= fade
                if sums[key][0] < 1e-3:  # a robot no longer seen (or a slot a plan has moved on)
                    del sums[key]
        for a, b, slot in zip(seen, expected, slots, strict=True):
            track = sums.setdefault((float(slot[0]), float(slot[1])), np.zeros(9))
            track += (1.0, a[0], a[1], b[0], b[1], b[0] * a[0], b[0] * a[1], b[1] * a[0], b[1] * a[1])
        h = np.zeros(4)  # Σ w (b − b̄)(a − ā)ᵀ over the tracks, row-major
        weight = 0.0
        for w, ax, ay, bx, by, *ba in sums.values():
            if w > 0:
                h += np.array(ba) - np.array([bx * ax, bx * ay, by * ax, by * ay]) / w
                weight += w
        if weight > 0 and h[0] + h[3] > TURN_SPREAD * weight:
            return math.atan2(h[1] - h[2], h[0] + h[3])
        return None
