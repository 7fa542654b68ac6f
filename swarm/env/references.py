"""What each robot's follower brain holds as its reference: its slot, how fast it moves, its recent path.

The environment observes these; they live in the brains (:class:`agents.flock.FollowerFlock`),
one flock per brain, and a handover or a crash gives robots new brains. This
keeps the environment's copy of them, as ``(n, ...)`` arrays by robot, in step.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from agents.flock import FollowerFlock
from swarm.run.indexing import as_rows
from swarm.run.runner import FollowerView

FloatArray = NDArray[np.float64]


class References:
    """Every robot's slot, slot velocity and path window, from the run's follower brains.

    A robot without a brain (a leader, a robot down, one not yet following) has
    its slot where it stands, still, and a window of that one point.

    Args:
        n: robots.
        window: points of the path window, oldest first.

    Attributes:
        slot: ``(n, 2)`` where each robot's slot is now.
        slot_velocity: ``(n, 2)`` how fast it moves.
        path: ``(n, window, 2)`` the last points of its path of slots, oldest first.
        has_slot: ``(n,)`` whether a brain gives the robot a slot.
    """

    def __init__(self, n: int, window: int) -> None:
        self.window = window
        self.slot = np.zeros((n, 2))
        self.slot_velocity = np.zeros((n, 2))
        self.path = np.zeros((n, window, 2))
        self.has_slot = np.zeros(n, dtype=bool)
        self._no_slot = np.arange(n)
        self._no_slot_rows = as_rows(self._no_slot)
        # Per brain view (the flock and its first row): the flock, its length then, its robots.
        self._seen: dict[tuple[FollowerFlock, int], tuple[int, slice | NDArray[np.intp]]] = {}

    def update(self, views: list[FollowerView], pose: FloatArray) -> None:
        """Take in the brains whose reference grew or that are new; ``pose`` ``(n, 3)`` as the robots know it.

        References grow at the IMU rate (10 Hz), a tenth of the ticks, so most
        steps this only compares one length per brain; who has a slot at all is
        worked out again only when the set of brains changes (a handover, a crash).
        """
        k = self.window
        seen: dict[tuple[FollowerFlock, int], tuple[int, slice | NDArray[np.intp]]] = {}
        for view in views:
            brain, rows, robots = view.brain, view.rows, view.robots
            m = len(brain.slots)
            known = self._seen.get((brain, rows.start))
            seen[brain, rows.start] = (m, robots)
            if known is not None and known[0] == m:
                continue
            if m == 0:  # not a symbol yet: the slot is where the brain was anchored
                self.slot[robots] = brain.start[rows, :2]
                self.slot_velocity[robots] = 0.0
                self.path[robots] = brain.start[rows, None, :2]
                continue
            if known is not None and m == known[0] + 1 and m > k:
                # One sample more, the usual case: the window moves on by one.
                window = self.path[robots]  # a view when robots is a slice, else a copy put back below
                window[:, :-1] = window[:, 1:]
                window[:, -1] = brain.slot[rows]
                self.path[robots] = window
            else:
                points = np.asarray(brain.slots[-k:])[:, rows].transpose(1, 0, 2)  # (robots, ≤ k, 2)
                self.path[robots, k - points.shape[1] :] = points
                self.path[robots, : k - points.shape[1]] = points[:, :1]
            self.slot[robots] = brain.slot[rows]
            self.slot_velocity[robots] = brain.slot_velocity[rows]
        if seen.keys() != self._seen.keys():
            self.has_slot[:] = False
            for _, robots in seen.values():
                self.has_slot[robots] = True
            self._no_slot = np.flatnonzero(~self.has_slot)
            self._no_slot_rows = as_rows(self._no_slot)
            self.slot_velocity[self._no_slot] = 0.0
        self._seen = seen
        if self._no_slot.size:
            none = self._no_slot_rows
            xy = pose[none, :2]
            self.slot[none], self.path[none] = xy, xy[:, None, :]
