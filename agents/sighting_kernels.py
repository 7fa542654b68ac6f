"""The compiled loops of a follower's range-and-bearing correction, one robot (a flock's row) at a time.

:meth:`agents.flock.FollowerFlock.flush` takes a cycle's readings of all of a flock's robots in
two calls: :func:`place` puts each robot's readings of the leader and of the ranks ahead in its
own frame, and :func:`see` closes each robot's loop on them (:meth:`agents.flock.FollowerFlock.see`
says how; :func:`fit_turn` is its turn, :mod:`agents.sighted_turn`). Rows are independent: each
reads and writes its own row of the flock's arrays, so a flock of one is the lone robot's brain.

Kept apart from the flock so that importing the brains does not load numba
(:func:`agents.flock.load_kernels`). Each expression is written in the order of operations of the
numpy code it replaced (tests/test_sightings.py keeps it as the reference); no ``fastmath``.
``sin``, ``cos``, ``atan2``, ``exp`` and ``hypot`` are the C library's, as numpy's and ``math``'s
are, except ``math.hypot``: CPython has its own algorithm, which differs from the C library's in
the last bit about once in 160 calls. The distances the correction took from ``math.hypot``
(whether a slot moves, how far the stream went since a robot's last fit) come in computed
(:meth:`agents.flock.FollowerFlock._take`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.types import boolean, float64, int64, void

SEEN_GATE_M = 0.5
"""m: a robot (but the leader) seen farther than this from where the correction expects it is not drift."""

SEEN_STALE_S = 0.5
"""s: a follower whose stream has been silent this long takes no sightings."""

TURN_TRAVEL = 10.0
"""m: how far back along the leader's path the sightings fit the turn, older ones fading as the
leader travels on (a gyro's drift and a turn's scale error change it over metres, not seconds)."""

TURN_SPREAD = 2.0
"""m²: the sightings fit a turn once their expected places spread this much about their mean
(mean square): before, over a few metres of a straight path, the turn is left as it was."""

FADED = 1e-3
"""A slot's weight below which its sums are dropped (a robot no longer seen, or a slot a plan moved on)."""


@njit(
    void(
        float64[:, :],
        int64[:],
        int64[:],
        float64[:, :],
        int64[:],
        float64[:],
        float64[:],
        int64[:],
        float64[:, :],
        float64[:, :],
        int64[:],
    ),
    cache=True,
)
def place(
    pose: np.ndarray,
    robot: np.ndarray,
    leader: np.ndarray,
    table: np.ndarray,
    targets: np.ndarray,
    distances: np.ndarray,
    bearings: np.ndarray,
    bounds: np.ndarray,
    seen: np.ndarray,
    slots: np.ndarray,
    placed: np.ndarray,
) -> None:
    """Robot ``robot[i]``'s readings ``bounds[i]:bounds[i + 1]`` of ``targets`` at ``distances``,
    ``bearings`` from ``pose[i]``, following ``leader[i]``: where it sees those it closes its loop
    on, into ``seen``, and their slots into ``slots``, rows ``placed[i]:placed[i + 1]``
    (``placed[0]`` given). ``table`` holds the slots each robot reads, rows ``bounds[i] + 2i`` on:
    its leader's, its own, then its targets', in order.

    It closes its loop on the leader it follows, and on the robots whose slots are nearer the
    leader's than its own: the ranks ahead of it, which see the leader or ranks ahead of them in
    turn (a rank behind would feed its own error back). A reading at ``distance``, ``bearing``
    puts its robot at ``(x + distance·cos(θ + bearing), y + distance·sin(θ + bearing))``. The
    last row of each robot is the robot itself where its pose puts it, its slot NaN
    (:data:`agents.flock.OWN`): what :func:`see` measures its own tracking lag by. ``seen`` and
    ``slots`` have room for every reading and a row more per robot.
    """
    k = placed[0]
    for i in range(pose.shape[0]):
        x, y, th = pose[i, 0], pose[i, 1], pose[i, 2]
        base = bounds[i] + 2 * i  # its leader's slot; its own next, then its targets'
        lx, ly = table[base, 0], table[base, 1]
        reach = math.hypot(table[base + 1, 0] - lx, table[base + 1, 1] - ly)
        for j in range(bounds[i], bounds[i + 1]):
            target, slot = targets[j], j + 2 * i + 2
            if target != leader[i]:
                if target == robot[i]:
                    continue
                if not math.hypot(table[slot, 0] - lx, table[slot, 1] - ly) < reach - 1e-9:
                    continue
            angle = th + bearings[j]
            seen[k, 0] = x + distances[j] * math.cos(angle)
            seen[k, 1] = y + distances[j] * math.sin(angle)
            slots[k, 0], slots[k, 1] = table[slot, 0], table[slot, 1]
            k += 1
        seen[k, 0], seen[k, 1] = x, y
        slots[k, 0], slots[k, 1] = math.nan, math.nan
        k += 1
        placed[i + 1] = k


@njit(
    void(
        int64,
        float64,
        float64[:],
        float64[:, :],
        float64[:, :],
        float64[:, :],
        float64[:, :, :],
        float64[:, :, :],
        int64[:],
        float64[:, :],
        float64[:],
    ),
    cache=True,
)
def fit_turn(
    row: int,
    travel: float,
    ahead: np.ndarray,
    seen: np.ndarray,
    expected: np.ndarray,
    slots: np.ndarray,
    known: np.ndarray,
    sums: np.ndarray,
    count: np.ndarray,
    at: np.ndarray,
    fitted: np.ndarray,
) -> None:
    """One cycle's sightings of robot ``row``: robots in ``slots`` (the formation's frame) seen at
    ``seen`` and expected at ``expected`` (its own frame), the stream at ``ahead``, ``travel`` m on
    from where it was at the row's last fit (``at[row]``, NaN before the first). Writes into
    ``fitted[0]`` the turn that takes the expected tracks onto the seen ones, rad, or NaN while the
    tracks spread less than :data:`TURN_SPREAD` (:mod:`agents.sighted_turn`).

    The row's sums are ``sums[row, :count[row]]``, one per slot in ``known[row]``, in the order the
    slots were first seen; faded by the leader's travel, a slot whose weight falls below
    :data:`FADED` is dropped, the others keeping their order. The sightings add to their slots' sums
    in their order (a slot first seen now is appended, once should it come twice; slots are equal
    as floats, 0.0 is −0.0), and the tracks' sums are added up from zero in the slots' order: as
    the numpy code did with ``np.add.at`` and ``np.add.accumulate``. ``known`` and ``sums`` have
    room for every sighting as a new slot (:meth:`agents.sighted_turn.SightedTurns.reserve`).
    """
    n = count[row]
    if not math.isnan(at[row, 0]):
        fade = math.exp(-travel / TURN_TRAVEL)
        kept = 0
        for u in range(n):
            for c in range(sums.shape[2]):
                sums[row, u, c] *= fade
            if sums[row, u, 0] >= FADED:
                if kept != u:
                    known[row, kept, 0], known[row, kept, 1] = known[row, u, 0], known[row, u, 1]
                    for c in range(sums.shape[2]):
                        sums[row, kept, c] = sums[row, u, c]
                kept += 1
        n = kept
    at[row, 0], at[row, 1] = ahead[0], ahead[1]
    for j in range(seen.shape[0]):
        sx, sy = slots[j, 0], slots[j, 1]
        u = 0
        while u < n and not (known[row, u, 0] == sx and known[row, u, 1] == sy):
            u += 1
        if u == n:  # a robot seen for the first time, or again after a while
            known[row, u, 0], known[row, u, 1] = sx, sy
            for c in range(sums.shape[2]):
                sums[row, u, c] = 0.0
            n += 1
        a0, a1, b0, b1 = seen[j, 0], seen[j, 1], expected[j, 0], expected[j, 1]
        s = sums[row, u]
        s[0] += 1.0
        s[1] += a0
        s[2] += a1
        s[3] += b0
        s[4] += b1
        s[5] += b0 * a0
        s[6] += b0 * a1
        s[7] += b1 * a0
        s[8] += b1 * a1
    count[row] = n
    # Per track w (b − b̄)(a − ā)ᵀ = Σ b·aᵀ − Σb·Σaᵀ / w, row-major, and w; over the tracks from zero.
    h0 = h1 = h2 = h3 = weight = 0.0
    for u in range(n):
        s = sums[row, u]
        h0 += s[5] - s[3] * s[1] / s[0]
        h1 += s[6] - s[3] * s[2] / s[0]
        h2 += s[7] - s[4] * s[1] / s[0]
        h3 += s[8] - s[4] * s[2] / s[0]
        weight += s[0]
    if weight > 0 and h0 + h3 > TURN_SPREAD * weight:
        fitted[0] = math.atan2(h1 - h2, h0 + h3)
    else:
        fitted[0] = math.nan


@njit(
    void(
        int64[:],
        float64[:],
        float64[:],
        float64[:, :],
        float64[:],
        boolean[:],
        int64[:],
        float64[:, :],
        float64[:, :],
        float64,
        boolean,
        float64,
        float64[:],
        float64[:, :],
        float64[:, :],
        float64[:],
        float64[:],
        float64[:, :],
        float64[:, :],
        float64[:, :],
        float64[:],
        float64[:],
        float64[:, :, :],
        float64[:, :, :],
        int64[:],
        float64[:, :],
    ),
    cache=True,
)
def see(
    rows: np.ndarray,
    now: np.ndarray,
    tau: np.ndarray,
    ahead: np.ndarray,
    travel: np.ndarray,
    moving: np.ndarray,
    bounds: np.ndarray,
    seen: np.ndarray,
    slots: np.ndarray,
    stream_t: float,
    stream_moving: bool,
    heading: float,
    leader_slot: np.ndarray,
    start: np.ndarray,
    offset: np.ndarray,
    start_cos: np.ndarray,
    start_sin: np.ndarray,
    slot: np.ndarray,
    slot_velocity: np.ndarray,
    correction: np.ndarray,
    turn: np.ndarray,
    seen_at: np.ndarray,
    known: np.ndarray,
    sums: np.ndarray,
    count: np.ndarray,
    at: np.ndarray,
) -> None:
    """Entry ``i`` of a cycle's sightings: robot ``rows[i]`` sees robots at ``seen`` whose slots are
    ``slots`` (rows ``bounds[i]:bounds[i + 1]``) at ``now[i]``, closing its loop over ``tau[i]`` s
    (:meth:`agents.flock.FollowerFlock.see` says how and why).

    ``ahead[i]`` is where the stream puts the leader at ``now[i]`` (its last sample at
    ``stream_t``, carried on at its velocity), ``travel[i]`` how far that is from the row's last
    fit, ``moving[i]`` whether the row's slot moves, ``stream_moving`` whether the stream does.
    The rest is the flock's: its heading and the followed leader's slot, and per row its start
    pose (with the cosine and sine of its angle), offset, slot and its velocity, correction, turn,
    when it last saw (NaN: never), and its turn fit's arrays (:func:`fit_turn`). A row's
    correction, slot, turn, ``seen_at`` and fit change; nothing else does.
    """
    longest = 0
    for i in range(rows.shape[0]):
        longest = max(longest, bounds[i + 1] - bounds[i])
    kept_seen = np.empty((longest, 2))
    kept_expected = np.empty((longest, 2))
    kept_slots = np.empty((longest, 2))
    errors = np.empty((longest, 2))
    leads = np.empty(longest, dtype=np.bool_)
    fitted = np.empty(1)
    lx, ly = leader_slot[0], leader_slot[1]
    for i in range(rows.shape[0]):
        lo, hi = bounds[i], bounds[i + 1]
        if lo == hi or now[i] - stream_t > SEEN_STALE_S:
            continue
        r = rows[i]
        late = now[i] - stream_t
        late = 0.0 if late < 0.0 else late
        own = -1  # the first row that is this robot itself, if any
        for j in range(lo, hi):
            if math.isnan(slots[j, 0]):
                own = j
                break
        lag_x = lag_y = 0.0
        if own >= 0:
            lag_x = seen[own, 0] - (slot[r, 0] + slot_velocity[r, 0] * late)
            lag_y = seen[own, 1] - (slot[r, 1] + slot_velocity[r, 1] * late)
        angle = heading + turn[r]
        c, s = math.cos(angle), math.sin(angle)
        cr, sr = start_cos[r], start_sin[r]
        m = 0
        for j in range(lo, hi):
            is_leader = slots[j, 0] == lx and slots[j, 1] == ly
            if own >= 0 and (math.isnan(slots[j, 0]) or not (is_leader or moving[i])):
                continue
            sx, sy = seen[j, 0], seen[j, 1]
            if own >= 0 and not is_leader:
                sx, sy = sx - lag_x, sy - lag_y
            vx, vy = slots[j, 0] - lx, slots[j, 1] - ly
            qx = ahead[i, 0] + (c * vx - s * vy) - offset[r, 0]
            qy = ahead[i, 1] + (c * vy + s * vx) - offset[r, 1]
            ex = start[r, 0] + (cr * qx - sr * qy)
            ey = start[r, 1] + (cr * qy + sr * qx)
            kept_seen[m, 0], kept_seen[m, 1] = sx, sy
            kept_expected[m, 0], kept_expected[m, 1] = ex, ey
            kept_slots[m, 0], kept_slots[m, 1] = slots[j, 0], slots[j, 1]
            errors[m, 0], errors[m, 1] = sx - ex, sy - ey
            leads[m] = is_leader
            m += 1
        # The near ones, in order, moved to the front, element by element: copying rows
        # (``kept[near] = kept[j]``) cost numba about 4 s more to compile.
        near = 0
        for j in range(m):
            gap = math.hypot(errors[j, 0] - correction[r, 0], errors[j, 1] - correction[r, 1])
            if leads[j] or gap < SEEN_GATE_M:
                kept_seen[near, 0], kept_seen[near, 1] = kept_seen[j, 0], kept_seen[j, 1]
                kept_expected[near, 0], kept_expected[near, 1] = kept_expected[j, 0], kept_expected[j, 1]
                kept_slots[near, 0], kept_slots[near, 1] = kept_slots[j, 0], kept_slots[j, 1]
                errors[near, 0], errors[near, 1] = errors[j, 0], errors[j, 1]
                near += 1
        if near == 0:
            continue
        if stream_moving:
            fit_turn(
                r,
                travel[i],
                ahead[i],
                kept_seen[:near],
                kept_expected[:near],
                kept_slots[:near],
                known,
                sums,
                count,
                at,
                fitted,
            )
            if not math.isnan(fitted[0]):
                turn[r] = fitted[0]
        error_x = error_y = 0.0
        for j in range(near):
            error_x += errors[j, 0]
            error_y += errors[j, 1]
        error_x, error_y = error_x / near, error_y / near
        last = seen_at[r]
        dt = now[i] - (now[i] - 0.1 if math.isnan(last) else last)
        seen_at[r] = now[i]
        gain = (0.0 if dt < 0.0 else dt) / tau[i]
        gain = 1.0 if gain > 1.0 else gain
        step_x = (error_x - correction[r, 0]) * gain
        step_y = (error_y - correction[r, 1]) * gain
        correction[r, 0] += step_x
        correction[r, 1] += step_y
        slot[r, 0] += step_x
        slot[r, 1] += step_y
