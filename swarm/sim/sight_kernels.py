"""The range-and-bearing sensor's line-of-sight tests, compiled: which pairs of robots see each other.

Every pair of robots within range is a segment between their centres, blocked
when it passes strictly inside another robot's disc or an obstacle's circle.
Tested pair by pair against every disc that is n(n−1)/2 × n tests: at a
thousand robots some 5·10⁸, seconds a reading. Here the robots are sorted
into a uniform grid once per reading; the pairs within ``max_range`` come
from the cells around each robot, and a segment is tested only against the
discs of the cells it can reach, column by column from the observer outwards
(or row by row, whichever axis it runs along more), stopping at the first
disc that blocks it. Which discs are tested, and in what order, changes
nothing of the result: each test is :func:`crosses`, the arithmetic of the
numpy code this replaces written for one segment and one disc in the same
order of operations (no ``fastmath``), and the cells visited cover every
disc whose centre is within the largest radius of the segment, with room
to spare for rounding (a disc farther off cannot pass the test).

The kernels have explicit signatures, so they are compiled when this module is
first imported and cached beside it (``cache=True``), as :mod:`swarm.sim.kernels`
is. :mod:`swarm.sim.range_bearing` imports it when a sensor is built (a run's or
a world process's, before its clock starts) or first read, so that a scenario
without the sensor neither compiles nor loads it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.types import Tuple, boolean, float64, int64

PAIRS = Tuple((int64[:], int64[:]))
"""Two ``(k,)`` index arrays: the first and second robot of each pair."""


@njit(cache=True)
def crosses(
    x0: float, y0: float, dx: float, dy: float, length2: float, cx: float, cy: float, r2: float
) -> bool:
    """Whether the segment from ``(x0, y0)`` along ``(dx, dy)`` (``length2 = dx² + dy²``) passes
    strictly inside the disc at ``(cx, cy)`` of squared radius ``r2``: its nearest point to the
    centre is nearer than the radius (a segment that only touches the disc is not blocked).

    >>> crosses(0.0, 0.0, 2.0, 0.0, 4.0, 1.0, 0.5, 0.36), crosses(0.0, 0.0, 2.0, 0.0, 4.0, 1.0, 0.5, 0.25)
    (True, False)
    """
    wx, wy = cx - x0, cy - y0  # from the segment's start to the centre
    t = (wx * dx + wy * dy) / (length2 if length2 > 0 else 1.0)
    if t < 0.0:  # clipped into [0, 1] as np.maximum and np.minimum clip: a NaN stays NaN
        t = 0.0
    elif t > 1.0:
        t = 1.0
    ox, oy = wx - t * dx, wy - t * dy
    return ox * ox + oy * oy < r2


@njit(cache=True)
def _cell(p: float, low: float, size: float, count: int) -> int:
    """The grid column (or row) of coordinate ``p``, clipped into ``0 … count − 1``: monotone in ``p``.

    Clipped as a float (numba's ``math.floor`` would give an integer, which a coordinate less a
    range of 1e300 overflows).
    """
    k = np.floor((p - low) / size)
    if not k > 0.0:  # (or NaN)
        return 0
    return int(min(k, count - 1.0))


@njit(cache=True)
def _blocked_by_robots(
    i: int,
    j: int,
    xy: np.ndarray,
    r2: np.ndarray,
    reach: float,
    low: np.ndarray,
    size: float,
    shape: np.ndarray,
    start: np.ndarray,
    items: np.ndarray,
) -> bool:
    """Whether the segment from robot ``i`` to robot ``j`` passes inside any other robot's disc.

    ``reach`` is the largest radius with room for rounding: every disc that can block has its
    centre within it of the segment. Along the axis ``u`` the segment runs along more, the
    columns from ``i``'s side to ``j``'s; in each, the rows of the cells within ``reach`` of the
    part of the segment within ``reach`` of the column.
    """
    ax, ay, bx, by = xy[i, 0], xy[i, 1], xy[j, 0], xy[j, 1]
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    u = 0 if abs(dx) >= abs(dy) else 1  # the axis of the columns
    v = 1 - u
    au, av, bu, bv = xy[i, u], xy[i, v], xy[j, u], xy[j, v]
    slope = (bv - av) / (bu - au) if bu != au else 0.0
    seg_lo, seg_hi = min(au, bu), max(au, bu)
    first = _cell(seg_lo - reach, low[u], size, shape[u])
    last = _cell(seg_hi + reach, low[u], size, shape[u])
    step = 1
    if au > bu:  # from i's side
        first, last, step = last, first, -1
    for col in range(first, last + step, step):
        s0 = max(low[u] + col * size - reach, seg_lo)
        s1 = min(low[u] + (col + 1) * size + reach, seg_hi)
        v0, v1 = av + (s0 - au) * slope, av + (s1 - au) * slope
        row_lo = _cell(min(v0, v1) - reach, low[v], size, shape[v])
        row_hi = _cell(max(v0, v1) + reach, low[v], size, shape[v])
        for row in range(row_lo, row_hi + 1):
            cell = row * shape[0] + col if u == 0 else col * shape[0] + row
            for e in range(start[cell], start[cell + 1]):
                k = items[e]
                if k != i and k != j and crosses(ax, ay, dx, dy, length2, xy[k, 0], xy[k, 1], r2[k]):
                    return True
    return False


@njit(cache=True)
def _grow(a: np.ndarray, used: int, more: int) -> np.ndarray:
    """``a`` with room for ``more`` entries after its first ``used`` (and at least twice the room)."""
    out = np.empty(max(2 * a.size, used + more), dtype=a.dtype)
    for k in range(used):  # a loop: a slice assignment costs numba seconds of compiling
        out[k] = a[k]
    return out


@njit(cache=True)
def _sort(a: np.ndarray, count: int) -> None:
    """Sort the first ``count`` entries of ``a`` in place, by insertion: a robot's candidates come
    cell by cell, each cell's in id order, so they are nearly sorted and few (and numba's
    ``np.sort`` alone costs two seconds of compiling)."""
    for k in range(1, count):
        item = a[k]
        m = k
        while m > 0 and a[m - 1] > item:
            a[m] = a[m - 1]
            m -= 1
        a[m] = item


@njit(PAIRS(float64[:, :], float64[:], float64, boolean, float64[:, :]), cache=True)
def open_pairs(
    xy: np.ndarray, radii: np.ndarray, max_range: float, robots_occlude: bool, circles: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The pairs ``i < j`` of robots at ``xy`` (``(n, 2)``) whose centres are at most ``max_range``
    apart (``inf`` allowed) with a segment between them that passes inside no other robot's disc
    (``radii``; if ``robots_occlude``) and no circle of ``circles`` (``(m, 3)`` rows ``x, y,
    radius``): ``(i, j)``, ordered by ``i``, then ``j``.

    >>> xy = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    >>> i, j = open_pairs(xy, np.full(3, 0.2), math.inf, True, np.zeros((0, 3)))
    >>> i.tolist(), j.tolist()
    ([0, 1], [1, 2])
    """
    n = xy.shape[0]
    first = np.empty(max(n, 16), dtype=np.int64)
    second = np.empty(max(n, 16), dtype=np.int64)
    if n < 2:
        return first[:0], second[:0]
    r2 = radii * radii
    reach_max = 0.0
    for k in range(n):
        reach_max = max(reach_max, radii[k])
    low = np.array([xy[0, 0], xy[0, 1]])
    high = low.copy()
    for k in range(n):
        for a in range(2):
            low[a] = min(low[a], xy[k, a])
            high[a] = max(high[a], xy[k, a])
    scale = max(max(abs(low[0]), abs(low[1])), max(abs(high[0]), abs(high[1])))
    slack = 1e-9 * (1.0 + scale + reach_max)  # far more than any rounding of the tests or the cells
    reach = reach_max + slack
    width, height = high[0] - low[0], high[1] - low[1]
    # Cells of about one robot each (never narrower than a disc), or a range wide if robots do not
    # occlude (the cells then only gather the pairs in range).
    size = max(2.0 * reach_max, math.sqrt(width * height / n), max(width, height) / n, slack)
    if not robots_occlude and math.isfinite(max_range):
        size = max(size, max_range)
    if not (math.isfinite(size) and math.isfinite(width) and math.isfinite(height)):
        size = 1.0  # robots some 1e154 m apart (the area overflows): one cell, every disc tested
        width = height = 0.0
    shape = np.array([int(width / size) + 1, int(height / size) + 1])
    cells = shape[0] * shape[1]
    cell_of = np.empty(n, dtype=np.int64)
    start = np.zeros(cells + 1, dtype=np.int64)
    for k in range(n):
        cell_of[k] = _cell(xy[k, 1], low[1], size, shape[1]) * shape[0] + _cell(
            xy[k, 0], low[0], size, shape[0]
        )
        start[cell_of[k] + 1] += 1
    for c in range(cells):
        start[c + 1] += start[c]
    items = np.empty(n, dtype=np.int64)
    fill = start[:-1].copy()
    for k in range(n):  # robots in id order within each cell
        items[fill[cell_of[k]]] = k
        fill[cell_of[k]] += 1

    occlude = robots_occlude and n > 2
    finite = math.isfinite(max_range)
    ring = max_range + slack
    candidates = np.empty(n, dtype=np.int64)
    found = 0
    for i in range(n):
        count = 0  # the robots after i in the cells within range (all after i if the range is inf)
        if finite:
            col_lo = _cell(xy[i, 0] - ring, low[0], size, shape[0])
            col_hi = _cell(xy[i, 0] + ring, low[0], size, shape[0])
            row_lo = _cell(xy[i, 1] - ring, low[1], size, shape[1])
            row_hi = _cell(xy[i, 1] + ring, low[1], size, shape[1])
            for row in range(row_lo, row_hi + 1):
                for col in range(col_lo, col_hi + 1):
                    cell = row * shape[0] + col
                    for e in range(start[cell], start[cell + 1]):
                        if items[e] > i:
                            candidates[count] = items[e]
                            count += 1
        else:
            for j in range(i + 1, n):
                candidates[count] = j
                count += 1
        x0, y0 = xy[i, 0], xy[i, 1]
        kept = 0  # those i sees, moved to the front
        for c in range(count):
            j = candidates[c]
            dx, dy = xy[j, 0] - x0, xy[j, 1] - y0
            if not math.hypot(dx, dy) <= max_range:
                continue
            if occlude and _blocked_by_robots(i, j, xy, r2, reach, low, size, shape, start, items):
                continue
            length2 = dx * dx + dy * dy
            hidden = False
            for m in range(circles.shape[0]):
                if crosses(
                    x0, y0, dx, dy, length2, circles[m, 0], circles[m, 1], circles[m, 2] * circles[m, 2]
                ):
                    hidden = True
                    break
            if not hidden:
                candidates[kept] = j
                kept += 1
        if found + kept > first.size:
            first, second = _grow(first, found, kept), _grow(second, found, kept)
        _sort(candidates, kept)  # in id order
        for c in range(kept):
            first[found + c], second[found + c] = i, candidates[c]
        found += kept
    return first[:found], second[:found]


@njit(PAIRS(int64, int64[:], int64[:]), cache=True)
def both_ways(n: int, first: np.ndarray, second: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each pair ``(i, j)`` of ``n`` robots, ordered by ``i`` then ``j``, as the two readings
    ``i → j`` and ``j → i``: ``(observer, target)``, ordered by observer, then target.

    Row ``o`` of the result takes the pairs ``(i, o)`` (``i < o``, all before any ``(o, j)`` and
    in order of ``i``), then the pairs ``(o, j)`` in order of ``j``: ascending as it fills.

    >>> observer, target = both_ways(3, np.array([0, 1]), np.array([1, 2]))
    >>> observer.tolist(), target.tolist()
    ([0, 1, 1, 2], [1, 0, 2, 1])
    """
    fill = np.zeros(n + 1, dtype=np.int64)
    for k in range(first.size):
        fill[first[k] + 1] += 1
        fill[second[k] + 1] += 1
    for o in range(n):
        fill[o + 1] += fill[o]
    observer = np.empty(2 * first.size, dtype=np.int64)
    target = np.empty(2 * first.size, dtype=np.int64)
    for k in range(first.size):
        a, b = first[k], second[k]
        observer[fill[a]], target[fill[a]] = a, b
        fill[a] += 1
        observer[fill[b]], target[fill[b]] = b, a
        fill[b] += 1
    return observer, target
