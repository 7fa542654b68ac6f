"""The ``front`` handover: the new leader takes the front slot and the others move to the slots
that cost the least motion, on straight paths that keep them apart.

In the default ``keep`` handover every robot keeps its slot and only the role
moves. In ``front`` the formation is also re-formed around the new leader: it
takes the front (the place of the formation's reference point, the first
leader's slot) and every other robot a place of the formation. Which robot
goes where is the assignment of least total distance in the formation's frame,
every robot moving to its place along the straight line, all of them on one
common schedule. Two straight paths of a least-distance assignment never cross:
if they did, exchanging their ends would shorten both (the triangle
inequality); the paths that would pass the leader are ruled out, and then two
may cross, at different moments. What is checked, for every pair over the
whole schedule, is that no two robots come within a clearance of each other.
A stronger guarantee, CAPT's (Turpin, Michael & Kumar,
*Concurrent assignment and planning of trajectories for multiple robots*, IJRR
33(1), 2014: the least *squared* distances keep synchronised robots apart),
does not carry over: it leaves no robot free to be pinned to the front, and no
assignment it allows puts a robot ahead of one in front of it.

The shape is laid out around the new leader where it is: it does not move in
the formation's frame, the others re-form around it (moving the leader to the
old front instead would send it and the old leader head-on through each
other). Who computes it: the new leader, from what every robot is given and hears —
the formation's slots (mission data) and the plan its old leader broadcast —
never from where the robots truly are. It broadcasts the :class:`SlotPlan` (where
each robot's slot was when the plan started, where it goes, when, how fast);
each follower adopts the plan of the leader it follows, in that leader's term,
so all of them move on the same schedule (:func:`encode_plan`,
:func:`decode_plan`). A robot that missed it (rebooted) gets it again: the
leader repeats it every :data:`PLAN_EVERY_S`.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comms.wire import Frame, Key, Kind, encode

RELATIVE_SPEED = 0.35
"""m/s: how fast a slot moves in the formation's frame while the formation re-forms (on top of
the formation's own speed, within what every robot has to spare; a slot's feed-forward velocity
includes it)."""

MIN_DURATION_S = 2.0
"""s: the shortest re-forming, however short the moves."""

CLEARANCE = 0.35
"""Of the shape's spacing (its nearest two slots): how near each other two robots may come while
the formation re-forms."""

PLACES_TRIED = 8
"""How many places, nearest the front first, a new leader tries to take (an assignment each)."""

PLAN_EVERY_S = 1.0
"""s: how often a leader repeats its plan (for a robot that joins late or lost the first)."""

_HEADER = struct.Struct(">ddH")  # start, duration, robots
_ROW = struct.Struct(">4d")  # from x, from y, to x, to y
MAX_ROBOTS = 4096
"""The most robots a plan may carry (a frame of about 128 KB)."""


@dataclass(frozen=True, eq=False)
class SlotPlan:
    """Every robot's slot in the formation's frame, moving from ``start`` for ``duration`` seconds.

    Each slot goes from ``frm`` to ``to`` along the straight line, all on one
    schedule: the fraction ``s = 3τ² − 2τ³`` of the way at ``τ = (t − start)/duration``,
    so that a slot starts and stops moving without a jump in velocity.

    Attributes:
        frm: ``(n, 2)`` where each robot's slot was when the plan started, by robot id.
        to: ``(n, 2)`` where it goes.
        start: when the plan started, s.
        duration: how long the move takes, s (0: the slots are at ``to``).

    >>> plan = SlotPlan(np.array([[0.0, 0.0], [-1.0, 1.0]]), np.array([[-1.0, 1.0], [0.0, 0.0]]), 10.0, 4.0)
    >>> plan.offsets(12.0).tolist()  # half-way in time, half-way in space
    [[-0.5, 0.5], [-0.5, 0.5]]
    """

    frm: NDArray[np.float64]
    to: NDArray[np.float64]
    start: float = 0.0
    duration: float = 0.0

    @classmethod
    def fixed(cls, slots: ArrayLike) -> SlotPlan:
        """The slots the mission gives, standing still."""
        slots = np.asarray(slots, dtype=np.float64).reshape(-1, 2)
        return cls(slots, slots)

    def same(self, other: SlotPlan) -> bool:
        """Whether ``other`` is this very plan (a leader repeats its plan every :data:`PLAN_EVERY_S`)."""
        return (
            (self.start, self.duration) == (other.start, other.duration)
            and np.array_equal(self.frm, other.frm)
            and np.array_equal(self.to, other.to)
        )

    def fraction(self, t: float) -> float:
        """How far along its line each slot is at ``t``, 0 to 1."""
        if not self.duration > 0:
            return 1.0
        tau = min(max((t - self.start) / self.duration, 0.0), 1.0)
        return tau * tau * (3.0 - 2.0 * tau)

    def offsets(self, t: float) -> NDArray[np.float64]:
        """``(n, 2)`` every robot's slot at ``t``."""
        s = self.fraction(t)
        if s == 1.0:
            return self.to
        return self.frm + s * (self.to - self.frm)


def front_plan(plan: SlotPlan, slots: ArrayLike, front: int, leader: int, t: float) -> SlotPlan | None:
    """The plan a new ``leader`` broadcasts at ``t``: the formation re-formed with it in front.

    The formation's shape (``slots``, its front ``slots[front]``) is laid out
    with its front where the leader's slot is at ``t`` under ``plan`` (the plan
    followed until now): the leader does not move in the formation's frame, so
    the formation's heading, which every follower reads from the leader's
    motion, stays the formation's. Each other robot gets the place of the
    assignment with the least total distance from where its slot is, among the
    straight paths that keep :data:`CLEARANCE` of the shape's spacing from the
    leader; two straight paths of such an assignment never cross (uncrossing
    them would shorten both) unless a detour round the leader makes them: then
    they cross at different moments. What is checked is what matters, that,
    all moving on one schedule, no two robots come nearer each other than the
    clearance at any moment (:func:`closest_approach`). A robot right ahead of the leader would have to
    pass through it: then the leader takes the place nearest the front that
    it can (:data:`PLACES_TRIED` of them, nearest the front first), and the
    shape is restored around it; ``None`` if none will do. The move takes as
    long as the longest at :data:`RELATIVE_SPEED`, at least :data:`MIN_DURATION_S`.

    >>> slots = [[0.0, 0.0], [-1.0, 1.0], [-1.0, -1.0]]
    >>> front_plan(SlotPlan.fixed(slots), slots, 0, 1, 5.0).to.tolist()  # the old leader drops back right
    [[-2.0, 0.0], [-1.0, 1.0], [-2.0, 2.0]]
    >>> column = [[0.0, 0.0], [-1.0, 0.0]]  # no way past: robot 1 stays behind, in place
    >>> front_plan(SlotPlan.fixed(column), column, 0, 1, 5.0).to.tolist()
    [[0.0, 0.0], [-1.0, 0.0]]
    """
    slots = np.asarray(slots, dtype=np.float64).reshape(-1, 2)
    now = plan.offsets(t)
    gaps = np.hypot(*(slots[:, None, :] - slots[None, :, :]).T)
    clearance = CLEARANCE * (float(gaps[gaps > 0].min()) if len(slots) > 1 else 1.0)
    for place in np.argsort(gaps[front], kind="stable")[:PLACES_TRIED]:
        to = _around(now, slots - slots[place] + now[leader], leader, int(place), clearance)
        if to is not None:
            longest = float(np.hypot(*(to - now).T).max())
            return SlotPlan(now.copy(), to, float(t), max(longest / RELATIVE_SPEED, MIN_DURATION_S))
    return None


def _around(
    now: NDArray[np.float64], places: NDArray[np.float64], leader: int, place: int, clearance: float
) -> NDArray[np.float64] | None:
    """Every robot's new place, the leader at ``places[place]`` (where it is), the others by the least
    total distance on paths clear of the leader and of each other; ``None`` if there are none."""
    cost = np.hypot(*(now[:, None, :] - places[None, :, :]).T)
    blocked = 1.0 + 2.0 * cost.sum()  # more than any assignment without a blocked path costs
    cost += blocked * passes_near(now[:, None, :], places[None, :, :], now[leader], clearance)
    cost[leader, :] = cost[:, place] = blocked
    cost[leader, place] = 0.0
    from scipy.optimize import linear_sum_assignment  # 0.2–0.6 s to import: only when a plan is made

    robots, chosen = linear_sum_assignment(cost)
    to = places[chosen[np.argsort(robots)]]
    if cost[robots, chosen].max() >= blocked or closest_approach(now, to) < clearance:
        return None
    return to


def load_solver() -> None:
    """Import the assignment solver now, not at the first front handover: a process paced by the
    wall clock (``swarm agent``) calls it before its clock starts."""
    import scipy.optimize  # noqa: F401


def passes_near(
    a: NDArray[np.float64], b: NDArray[np.float64], point: NDArray[np.float64], radius: float
) -> NDArray[np.bool_]:
    """Whether the segment from ``a`` to ``b`` (broadcast together) comes within ``radius`` of
    ``point``, but for a segment that starts or ends there (the point's own).

    >>> a, b = np.array([[-1.0, 0.0], [-1.0, 2.0]]), np.array([[1.0, 0.0], [1.0, 2.0]])
    >>> passes_near(a, b, np.zeros(2), 1.0)  # through the point; 2 m past it
    array([ True, False])
    """
    way = b - a
    length2 = (way**2).sum(axis=-1)
    u = np.clip(((point - a) * way).sum(axis=-1) / np.where(length2 > 0, length2, 1.0), 0.0, 1.0)
    gap = np.linalg.norm(a + u[..., None] * way - point, axis=-1)
    ends = np.minimum(np.linalg.norm(a - point, axis=-1), np.linalg.norm(b - point, axis=-1))
    return (gap < radius) & (ends > 1e-9)


def closest_approach(frm: ArrayLike, to: ArrayLike) -> float:
    """The least distance between two robots moving from ``frm`` to ``to`` on one schedule.

    Both move the same fraction of their straight paths at every moment, so a
    pair's difference moves on a straight line too, and its least length is
    that line's distance from the origin.

    >>> closest_approach([[0.0, 0.0], [2.0, 0.0]], [[2.0, 1.0], [0.0, 1.0]])  # they swap: meet half-way
    0.0
    >>> closest_approach([[0.0, 0.0], [0.0, 1.0]], [[3.0, 0.0], [3.0, 1.0]])  # side by side
    1.0
    """
    frm, to = np.asarray(frm, dtype=np.float64), np.asarray(to, dtype=np.float64)
    if len(frm) < 2:
        return math.inf
    i, j = np.triu_indices(len(frm), 1)
    start, end = frm[i] - frm[j], to[i] - to[j]
    way = end - start
    length2 = (way**2).sum(axis=1)
    u = np.clip(-(start * way).sum(axis=1) / np.where(length2 > 0, length2, 1.0), 0.0, 1.0)
    return float(np.hypot(*(start + u[:, None] * way).T).min())


def encode_plan(
    plan: SlotPlan, sender: int, term: int, seq: int, t: float, key: Key = None, epoch: int = 0
) -> bytes:
    """A ``FORMATION`` frame carrying ``plan``, from its leader ``sender`` in ``term``."""
    rows = b"".join(_ROW.pack(*f, *g) for f, g in zip(plan.frm.tolist(), plan.to.tolist(), strict=True))
    payload = _HEADER.pack(plan.start, plan.duration, len(plan.frm)) + rows
    return encode(Frame(Kind.FORMATION, term, sender, seq, t, payload, epoch=epoch), key)


def decode_plan(frame: Frame, slots: ArrayLike) -> SlotPlan:
    """The plan a ``FORMATION`` frame carries, checked against the mission's ``slots``.

    Raises:
        ValueError: a malformed plan, or one no leader could have made: not one
            row per robot of the mission, a number that is not finite, or places
            that are neither the formation's shape each taken once nor where
            the slots stand (a plan that stops them). (A leader that
            could not re-form yet repeats the plan it took over, in which it
            is not in front.)
    """
    slots = np.asarray(slots, dtype=np.float64).reshape(-1, 2)
    payload = frame.payload
    if frame.kind != Kind.FORMATION or len(payload) < _HEADER.size:
        raise ValueError("not a formation plan")
    start, duration, n = _HEADER.unpack_from(payload)
    if n != len(slots) or len(payload) != _HEADER.size + n * _ROW.size:
        raise ValueError(f"a plan for {n} robots in {len(payload)} bytes; the mission has {len(slots)}")
    rows = np.frombuffer(payload, dtype=">f8", offset=_HEADER.size).reshape(n, 4).astype(np.float64)
    if not (math.isfinite(start) and math.isfinite(duration) and 0 <= duration <= 3600.0):
        raise ValueError(f"a plan starting at {start} for {duration} s")
    if not np.all(np.isfinite(rows)):
        raise ValueError("a plan with a number that is not finite")
    frm, to = rows[:, :2], rows[:, 2:]
    if not 0 <= frame.sender < n:
        raise ValueError(f"a plan from {frame.sender}, no robot of the mission")
    if np.array_equal(frm, to):  # the slots stop where they are (a robot went away mid-way)
        return SlotPlan(frm, to, start, duration)
    # Or the places are the formation's shape moved somewhere, each place taken once.
    places, shape = to - to.mean(axis=0), slots - slots.mean(axis=0)
    matches = (np.abs(places[:, None, :] - shape[None, :, :]) <= 1e-9).all(axis=2)  # [i, j]: i takes j
    if not (matches.any(axis=1).all() and sorted(matches.argmax(axis=1).tolist()) == list(range(n))):
        raise ValueError("a plan whose places are not the formation's, each taken once")
    return SlotPlan(frm, to, start, duration)
