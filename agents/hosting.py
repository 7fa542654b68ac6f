"""Brains hosted on one computer: robots that start following together share a flock, and
their electors share one connection and are ticked only when they have work.

When several robots' brains run on one computer (the simulator, or a base
station driving them) and hear the same frames on one connection, every robot
that starts following a leader at the same moment, in the same term, starts in
the same state and receives the same frames: its reconstruction of the
leader's path is the same, only its slot differs. A :class:`FlockHost` puts such
robots in one :class:`agents.flock.FollowerFlock` (decoded and integrated once);
each robot holds a :class:`FlockSeat` with a single follower's interface, so its
brain (:class:`agents.robot.RobotAgent`) does not know it is hosted.

"At the same moment" is one control cycle (:meth:`FlockHost.next_cycle`),
before the flock has drained anything: a robot that comes later gets a flock
of its own. The host drains each flock once per cycle, whichever seat asks.

Given the swarm's name, the host also hosts its robots' electors
(:class:`agents.election.ElectionHost`: every election frame decoded once) and
says which robots have anything to decide in a cycle (:meth:`FlockHost.due`):
a follower whose leader is alive and heard has nothing to do between two
heartbeats, and its brain (:meth:`agents.robot.RobotAgent.decide`) need not run.
With ``idle_heartbeats`` it need not run at the heartbeats either: the host
takes a heartbeat that would only renew a follower's lease for it, and its
brain catches up when it next has something to decide (a frame, its lease
lapsing, presence, an order).

The host also keeps its robots' estimators' filters (:meth:`FlockHost.estimator`)
as rows of one :class:`agents.odometry_fusion.FusionBank`: a brain that reads its
odometry stages the reading, and the bank takes every robot's in one compiled
call (a row is one robot's filter, the same bits in any bank). Each brain reads
and writes only its own rows; the simulator reads all their own poses at once
(:meth:`FlockHost.own_poses`), which is what each brain's
:attr:`agents.robot.RobotAgent.pose` gives, robot by robot.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.eightstar import StarCodec
from agents.election import ElectionHost
from agents.estimator import OWN, EstimatorConfig, LeaderEstimator
from agents.flock import FlockSeat, FollowerFlock
from agents.odometry_fusion import GYRO_HEADING, FusionBank
from agents.pursuit import PursuitConfig
from comms import keys
from comms.bus import Bus
from comms.wire import Key


class FlockHost:
    """The follower flocks (and, with ``swarm``, the electors) of the robots one computer hosts, on one
    connection.

    Args:
        bus: the host's connection (all its robots hear the same frames on it).
        codec: the swarm's codec.
        turn_with_leader: as :class:`agents.flock.FollowerFlock` takes it.
        key: the swarm's key.
        swarm: the swarm's name, to host the robots' electors too (``None``: flocks only).
        idle_heartbeats: with ``swarm``, let the electors' host take the heartbeats that would only
            renew a follower's lease (:class:`agents.election.ElectionHost`), so that its brain does
            not decide at them. Only where a follower's decision at such a heartbeat would do nothing
            else: its score must not read its pose (no goal), and it must not look for its leader's
            formation plans at every decision (front handovers); :meth:`due` then needs the batteries.
    """

    def __init__(
        self,
        bus: Bus,
        codec: StarCodec,
        turn_with_leader: bool = True,
        key: Key = None,
        swarm: str | None = None,
        idle_heartbeats: bool = False,
    ):
        self.bus = bus
        self.codec = codec
        self.turn_with_leader = turn_with_leader
        self.key = key
        self.cycle = 0
        self._open: dict[tuple[str, int, bool], FollowerFlock] = {}  # joinable this cycle
        self._drained: set[FollowerFlock] = set()  # the flocks drained this cycle
        self._flocks: list[FollowerFlock] = []  # the flocks some robot still follows through
        self._dropped: Counter[str] = Counter()  # what the flocks no one follows any more dropped
        self.elections = None if swarm is None else ElectionHost(bus, swarm, key, idle_heartbeats)
        # Doorbells: a presence token coming or going, an operator's order for one of its robots.
        self._presence = None if swarm is None else bus.watch(keys.presence(swarm, "*"))
        self._orders = None if swarm is None else bus.subscribe(keys.command(swarm, "*"))
        # The estimators' filters (from the first robot that fuses its odometry), and each robot's
        # current brain's row of its own pose (-1: none).
        self.filters: FusionBank | None = None
        self._own_rows = np.zeros(0, dtype=np.int64)

    def next_cycle(self) -> None:
        """A new control cycle: flocks may drain again, no robot joins an older flock, and the
        electors' frames of the last cycle are collected (before a robot boots or crashes in this one)."""
        self.cycle += 1
        self._open.clear()
        self._drained.clear()
        if self.elections is not None:
            self.elections.collect()

    def due(self, t: float, n: int, battery: NDArray[np.float64] | None = None) -> NDArray[np.bool_]:
        """``(n,)`` the robots ``0..n-1`` whose brain has something to decide at ``t``.

        Those whose elector has frames to read or a timer due (leaders: every
        cycle), everyone when a presence token came or went (each robot's own
        watch then has news), and a robot an operator sent an order. For any
        other robot :meth:`agents.robot.RobotAgent.decide` would do nothing.
        With ``idle_heartbeats``, a heartbeat that only renews a lease is then
        taken for the others (:meth:`agents.election.ElectionHost.settle`), with
        ``battery`` ``(n,)``, each robot's own charge now, what its brain would
        have scored itself from. Call it once a cycle, after the world's events
        (crashes, reboots).
        """
        elections = self.elections
        due = elections.due(t, n)
        if self._presence.drain():
            due[:] = True
        for message in self._orders.drain():
            robot = keys.robot_of(message.key)
            if robot is not None and robot < n:
                due[robot] = True
        if elections.idle_heartbeats:
            if battery is None:
                raise ValueError("a host that takes heartbeats for its robots needs their batteries")
            elections.settle(t, due, battery)
        return due

    def estimator(self, robot: int, config: EstimatorConfig, t0: float) -> LeaderEstimator:
        """Robot ``robot``'s new brain's estimator (booting at ``t0``), its filters rows of the host's
        bank (:attr:`filters`); its rows replace an earlier brain's in :meth:`own_poses`."""
        if config.mode == "odometry" and self.filters is None:
            self.filters = FusionBank(config=GYRO_HEADING)
        estimator = LeaderEstimator(config, t0, self.filters)
        if robot >= len(self._own_rows):
            self._own_rows = np.concatenate([self._own_rows, np.full(robot + 1 - len(self._own_rows), -1)])
        self._own_rows[robot] = -1 if estimator.rows is None else estimator.rows[OWN]
        return estimator

    def own_poses(self, robots: NDArray[np.intp]) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
        """Robots ``robots``' own poses (:meth:`agents.estimator.LeaderEstimator.own_pose`), in one call
        on the shared bank: ``(k,)`` which have one (their brain fuses its odometry and has read it),
        and their poses, ``(m, 3)``."""
        rows = np.full(len(robots), -1, dtype=np.int64)
        known = robots < len(self._own_rows)
        rows[known] = self._own_rows[robots[known]]
        have = rows >= 0
        if self.filters is None or not have.any():
            return np.zeros(len(robots), dtype=bool), np.zeros((0, 3))
        have[have] = self.filters.started(rows[have])
        return have, self.filters.poses(rows[have])

    def seat(
        self,
        robot: int,
        leader_key: str,
        term: int,
        start_pose: ArrayLike,
        offset: ArrayLike,
        pursuit: PursuitConfig,
        await_keyframe: bool,
        leader_slot: ArrayLike = (0.0, 0.0),
    ) -> FlockSeat:
        """Robot ``robot`` starts following the stream on ``leader_key`` (see :class:`FollowerFlock`)."""
        group = (leader_key, term, await_keyframe)
        flock = self._open.get(group)
        if flock is not None and not flock.started:
            return FlockSeat(flock, flock.join(robot, start_pose, offset, pursuit), self)
        flock = FollowerFlock(
            [robot],
            self.codec,
            self.bus,
            leader_key,
            [start_pose],
            [offset],
            [pursuit],
            turn_with_leader=self.turn_with_leader,
            key=self.key,
            await_keyframe=await_keyframe,
            term=term,
            leader_slot=leader_slot,
        )
        self._open[group] = flock
        self._flocks.append(flock)
        return FlockSeat(flock, 0, self)

    def seated(self) -> list[tuple[FollowerFlock, NDArray[np.intp], NDArray[np.intp]]]:
        """Every flock some robot follows through, as ``(flock, its robots, their rows)`` (``(k,)`` each):
        the seats open now (a robot leaves its seat when it leads, stops or crashes)."""
        seated = []
        for flock in self._flocks:
            rows = np.flatnonzero(flock.active)
            if len(rows):
                seated.append((flock, np.asarray(flock.robots, dtype=np.intp)[rows], rows))
        return seated

    def drain(self, flock: FollowerFlock) -> None:
        """Let ``flock`` receive, once per cycle."""
        if flock not in self._drained:
            self._drained.add(flock)
            flock.receive()

    def flush(self) -> None:
        """Have every flock take the readings its seats handed it since the last flush, a flock's in
        one pass (:meth:`agents.flock.FollowerFlock.flush`): once every robot has had its cycle's."""
        for flock in self._flocks:
            flock.flush()

    def dropped_by_reason(self) -> Counter[str]:
        """What its flocks' shared connection dropped, by reason, since it started."""
        counts = sum((flock.dropped_by_reason() for flock in self._flocks), Counter(self._dropped))
        return counts + self.bus.dropped()

    def forget(self, flock: FollowerFlock) -> None:
        """``flock`` has no robot left: no robot joins it."""
        if flock in self._flocks:
            self._flocks.remove(flock)
            self._dropped += flock.dropped_by_reason()
        for group, open_flock in list(self._open.items()):
            if open_flock is flock:
                del self._open[group]
