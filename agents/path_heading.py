"""The way a leader's stream goes, read from where it went: its positions, not its velocity.

A follower turns the formation with its leader's heading (:mod:`agents.flock`).
The stream's velocity direction is a poor reading of it: it lags a bend by the
curvature times the travel it is averaged over, and as the leader brakes each
sample's quantisation turns it (0.01–0.02 rad where the formation stopped,
which a slot 4 m away turns into 4–8 cm). The positions are what the codec
keeps right (error feedback), so the heading here is the tangent of the arc
through the stream's latest position and two behind it along its path: exact
on a circle, so no lag in a steady bend. Below :data:`TRACK_SPEED` it goes on
along the last arc for the distance travelled, so braking samples do not turn it.

>>> import numpy as np
>>> path = PathHeading()
>>> r, headings = 10.0, []
>>> for k in range(40):  # a circle of 10 m to the left, 5 cm a sample, heading +x at the start
...     a = 0.005 * k
...     headings.append(path.update(np.array([r * np.sin(a), r - r * np.cos(a)]), 0.5, a))
>>> abs(headings[-1] - 0.005 * 39) < 1e-6  # the tangent where the stream is: no lag
True
"""

from __future__ import annotations

import itertools
import math

from numpy.typing import NDArray

HEADING_CHORD = 0.35
"""m: once the stream has travelled twice this, the heading is the tangent at the stream's latest
position of the arc through its positions this far and twice this far back along its path (the
last chord's direction plus half its turn from the chord before: exact on a circle). Longer arcs
read a bend's changing curvature late: on ``experiment1``'s sharp route corners, with a column's
follower 1.2 m behind, the end-to-end error was 0.164 m with 0.5 m chords, 0.137 m with 0.35 m and
0.121 m with 0.25 m (0.105 m with the velocity's direction); shorter ones read the positions'
millimetres as turns, and ``wedge``'s corrected error grew again on one seed of three with 0.25 m."""

HEADING_CHORD_MIN = 0.1
"""m: until the stream (or a new leader's, from its keyframe) has travelled twice
:data:`HEADING_CHORD`, the arc is read over half the travel so far, once that half is this long
(before that, :meth:`PathHeading.update` has no reading)."""

HEADING_SMOOTH = 0.2
"""m: the arc's tangent is smoothed over this much travel around a prediction along the arc's
curvature: each sample's tangent is a few mrad off (the positions' mm), which at a far slot moved
it by centimetres a sample, and its pursuit with it."""

TRACK_SPEED = 0.2
"""m/s: the arc is read from samples this fast; slower (a braking leader, whose last samples'
positions are a few mm off to the side) the heading goes on from the last tangent along the arc's
curvature for the distance travelled since."""


class PathHeading:
    """The heading of one stream's path, sample by sample (see the module docstring)."""

    def __init__(self) -> None:
        self._track: list[tuple[float, float, float]] = []  # (travel, x, y) of the fast samples
        self._arc: tuple[float, float, float, float] | None = (
            None  # at the last sample: x, y, heading, curvature
        )

    @property
    def curvature(self) -> float | None:
        """1/m, left positive: the curvature of the arc the stream is on, ``None`` before it has one."""
        return None if self._arc is None else self._arc[3]

    def restart(self) -> None:
        """The stream may have jumped (a keyframe taken over): read the arc afresh."""
        self._track.clear()
        self._arc = None

    def update(self, position: NDArray, speed: float, previous: float) -> float | None:
        """The heading at the stream's new ``position`` (its speed ``speed``), ``previous`` the heading
        the follower had (the turn from it is taken the short way, so the heading goes on past ±π);
        ``None`` until the stream has travelled far enough."""
        x, y = float(position[0]), float(position[1])
        arc = self._arc
        step = math.hypot(x - arc[0], y - arc[1]) if arc is not None else 0.0
        if speed <= TRACK_SPEED:
            if arc is None:
                return None
            self._arc = (x, y, arc[2] + arc[3] * step, arc[3])
            return self._arc[2]
        track = self._track
        s = track[-1][0] + math.hypot(x - track[-1][1], y - track[-1][2]) if track else 0.0
        track.append((s, x, y))
        while len(track) > 2 and track[1][0] <= s - 2.0 * HEADING_CHORD:
            track.pop(0)
        chord = min(HEADING_CHORD, 0.5 * (s - track[0][0]))  # shorter, from the stream's start or keyframe
        if chord < HEADING_CHORD_MIN:
            return None
        mid, back = _along(track, s - chord), _along(track, s - 2.0 * chord)
        last = math.atan2(y - mid[1], x - mid[0])
        before = math.atan2(mid[1] - back[1], mid[0] - back[0])
        turn = (last - before + math.pi) % (2.0 * math.pi) - math.pi
        curvature = turn / chord
        tangent = previous + (last + 0.5 * turn - previous + math.pi) % (2.0 * math.pi) - math.pi
        if arc is None:
            heading = tangent  # the first reading: from the follower's heading to the arc's at once
        else:
            predicted = arc[2] + arc[3] * step
            heading = predicted + (tangent - predicted) * min(step / HEADING_SMOOTH, 1.0)
        self._arc = (x, y, heading, curvature)
        return heading


def _along(track: list[tuple[float, float, float]], s: float) -> tuple[float, float]:
    """Where a track of ``(travel, x, y)`` (travel increasing, from at or before ``s``) is at ``s``."""
    for (s0, x0, y0), (s1, x1, y1) in itertools.pairwise(track):
        if s1 >= s:
            f = (s - s0) / (s1 - s0) if s1 > s0 else 1.0
            return x0 + f * (x1 - x0), y0 + f * (y1 - y0)
    return track[-1][1], track[-1][2]
