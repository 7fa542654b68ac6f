"""A cycle's range-and-bearing readings of a flock's robots, queued until the flock takes them together.

Each robot's brain decides for itself what it hands on (:meth:`agents.robot.RobotAgent.on_range_bearing`:
its own pose, whom it follows, its own slots), in one :class:`Sightings` a cycle; what it sees is
then where it sees it, and the correction each row makes is independent of every other row's
(:meth:`agents.flock.FollowerFlock.see`). So a host that hosts many robots' followers in one
flock queues their readings as they come and takes them all in one pass
(:meth:`agents.flock.FollowerFlock.flush`): two compiled calls for the whole flock
(:mod:`agents.sighting_kernels`) rather than a few dozen small numpy calls per robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True, slots=True)
class Sightings:
    """One cycle of a follower's range-and-bearing sensor, as its brain hands it on: at ``now`` it read
    robots ``targets`` (ids) at ``distances`` m, ``bearings`` rad, from ``pose``, where it thinks it
    is (``(x, y, θ)`` in its odometry frame), following ``leader``; ``slots`` is every robot's slot
    in the formation's frame by id (a mission's tuple or a plan's array: only the leader's, this
    robot's and the targets' are read); its correction closes over ``tau`` s.

    Made for every robot every cycle and read once, where it is queued (:meth:`SightingQueue.add`),
    so it is not validated: the arrays are the caller's, not copied (views of a simulator's readings).
    """

    now: float
    pose: ArrayLike
    leader: int
    slots: ArrayLike
    targets: ArrayLike
    distances: ArrayLike
    bearings: ArrayLike
    tau: float


@dataclass(frozen=True)
class PlacedSightings:
    """Queued readings placed in their robots' frames: entry ``i`` is row ``rows[i]`` seeing robots
    at ``seen`` whose slots are ``slots`` (rows ``bounds[i]:bounds[i + 1]`` of each), at ``now[i]``,
    closing its loop over ``tau[i]`` s; ``into[i]`` is where its correction goes once taken."""

    rows: NDArray[np.int64]
    now: NDArray[np.float64]
    tau: NDArray[np.float64]
    bounds: NDArray[np.int64]
    seen: NDArray[np.float64]
    slots: NDArray[np.float64]
    into: list[NDArray[np.float64]]


class SightingQueue:
    """One cycle's readings of some of a flock's rows, in the order they were handed in.

    Robot 1 at the origin facing +x, following robot 0, reads it 1 m dead ahead: it closes its
    loop on it, and on itself where its pose puts it (its slot NaN, :data:`agents.flock.OWN`).

    >>> queue = SightingQueue()
    >>> sightings = Sightings(0.0, (0, 0, 0), 0, [[0, 0], [-1, 0]], [0], [1.0], [0.0], 1.0)
    >>> queue.add(0, 1, sightings, np.zeros(2))
    >>> placed = queue.take()
    >>> placed.seen.tolist(), placed.slots.tolist()
    ([[1.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [nan, nan]])
    """

    def __init__(self) -> None:
        self._clear()

    def _clear(self) -> None:
        self._queued: set[int] = set()
        self._rows: list[int] = []
        self._robots: list[int] = []
        self._leaders: list[int] = []
        self._now: list[float] = []
        self._tau: list[float] = []
        self._poses: list[float] = []  # x, y, θ of each
        self._table: list[NDArray[np.float64]] = []  # of each, its leader's slot, its own, its targets'
        self._targets: list[int] = []
        self._distances: list[NDArray[np.float64]] = []
        self._bearings: list[NDArray[np.float64]] = []
        self._counts: list[int] = []
        self._into: list[NDArray[np.float64]] = []

    def __len__(self) -> int:
        return len(self._rows)

    def __contains__(self, row: int) -> bool:
        return row in self._queued

    def add(self, row: int, robot: int, sightings: Sightings, into: NDArray[np.float64]) -> None:
        """Row ``row`` (robot ``robot``) read ``sightings``; ``into`` gets its correction once taken."""
        ids = np.asarray(sightings.targets, dtype=np.int64).tolist()
        slots = sightings.slots
        self._queued.add(row)
        self._rows.append(row)
        self._robots.append(robot)
        self._leaders.append(sightings.leader)
        self._now.append(sightings.now)
        self._tau.append(sightings.tau)
        self._poses += np.asarray(sightings.pose, dtype=np.float64).reshape(3).tolist()
        self._table.append(np.asarray(slots, dtype=np.float64)[[sightings.leader, robot, *ids]])
        self._targets += ids
        self._distances.append(np.asarray(sightings.distances, dtype=np.float64))
        self._bearings.append(np.asarray(sightings.bearings, dtype=np.float64))
        self._counts.append(len(ids))
        self._into.append(into)

    def take(self) -> PlacedSightings:
        """Every queued reading placed (:func:`agents.sighting_kernels.place`; at least one queued);
        the queue is emptied."""
        from agents.sighting_kernels import place  # numba: loaded with the first readings taken

        q = len(self._rows)
        bounds = np.zeros(q + 1, dtype=np.int64)
        np.cumsum(self._counts, out=bounds[1:])
        readings = int(bounds[-1])
        seen, slots = np.empty((readings + q, 2)), np.empty((readings + q, 2))
        placed = np.zeros(q + 1, dtype=np.int64)
        place(
            np.array(self._poses, dtype=np.float64).reshape(q, 3),
            np.array(self._robots, dtype=np.int64),
            np.array(self._leaders, dtype=np.int64),
            np.concatenate(self._table),
            np.array(self._targets, dtype=np.int64),
            np.concatenate(self._distances),
            np.concatenate(self._bearings),
            bounds,
            seen,
            slots,
            placed,
        )
        taken = PlacedSightings(
            np.array(self._rows, dtype=np.int64),
            np.array(self._now, dtype=np.float64),
            np.array(self._tau, dtype=np.float64),
            placed,
            seen[: placed[-1]],
            slots[: placed[-1]],
            self._into,
        )
        self._clear()
        return taken
