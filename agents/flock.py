"""The follower brains of many robots hosted together: one connection, one decoded stream, array maths.

A follower rebuilds the leader's path from the symbols and tracks its slot on it
(:mod:`agents.follower` says how). Robots whose brains run on one computer (the
simulator, or a base station driving several robots) receive the very same
frames on the same session, so the reconstruction of the leader's path is the
same for all of them: it is decoded and integrated once. What makes each
robot's slot its own is affine in that path (its start pose and its offset),
so every robot's slot, and its pursuit command, is one row of numpy arrays:

    slot_i(t) = start_i + R(θ_i) · (P_L(t) − o_i + R(ψ_L(t))·(o_i − o_L))

Everything is in the formation's **stream coordinates**, fixed when the first
leader starts: origin at the formation's reference point (that leader's slot,
``o = 0``), ``x`` the way the formation faced. ``o_i`` is robot ``i``'s slot
and ``o_L`` the slot of the leader followed, both in the formation's frame;
``P_L`` is that leader's position in stream coordinates, as its stream says,
and ``ψ_L`` its heading. Each robot knows how stream coordinates sit in its own
odometry frame from the start layout alone: it started at ``start_i``, in its
slot, facing the formation's way. So a handover changes nothing but ``o_L``
and the key the symbols come on: a new leader streams its own position in the
same coordinates, and every robot keeps its slot.

A single robot's brain is a flock of one (:class:`agents.follower.FollowerBrain`).
Robots that may receive different frames (each behind its own lossy link) need a
flock each.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.eightstar import StarCodec
from agents.messages import Keyframe, decode_keyframe, decode_symbols
from agents.path_heading import PathHeading
from agents.pursuit import PursuitConfig, PursuitGains, pursuit_command, pursuit_commands
from agents.reconstruct import VerletStream
from agents.sighted_turn import SightedTurns
from agents.sightings import SightingQueue, Sightings
from comms import keys
from comms.bus import Bus
from comms.wire import Inbox, Key, Kind

if TYPE_CHECKING:
    from agents.hosting import FlockHost
    from agents.reassign import SlotPlan

MOVING = 0.05
"""m/s: below this the reconstructed leader is taken as standing, its heading kept."""

OWN = np.full((1, 2), np.nan)
"""The slot of the sighting that is the follower itself: where its odometry puts it."""

HEADING_TRAVEL = 0.2
"""m: until the stream has gone far enough for its path's arc (:mod:`agents.path_heading`), the
formation's heading follows the reconstructed velocity's direction over about this much travel.
The codec's velocity is off by up to a sample's quantisation (a few cm/s when the leader brakes),
which turns a direction read at a low speed by a tenth of a radian; weighted by the distance
travelled, slow samples hardly turn it, and a moving leader's heading lags by the curvature times
this travel (0.01 rad on a 20 m turn): the arc has neither fault.
"""


def load_kernels() -> None:
    """Load the correction's compiled loops now (on a fresh install, compile them: a few seconds),
    not at a robot's first sightings: a process paced by the wall clock (``swarm agent``) calls it
    before its clock starts, since with leadership its robot may first follow mid-run."""
    from agents import sighting_kernels  # noqa: F401  (numba: imported here, not with the brains)


class FollowerFlock:
    """Followers of one leader, hosted together: each tracks its own slot on the one shared stream.

    Args:
        robots: the followers' ids, one row each from here on.
        codec: the swarm's codec.
        bus: the connection they share.
        leader_key: the key (or pattern) the leader's symbols come on.
        start_poses: ``(k, 3)`` where each started, ``(x, y, θ)`` in its own
            odometry frame: in its slot, facing the formation's way.
        offsets: ``(k, 2)`` each one's slot in the formation's frame.
        pursuit: each one's controller gains and limits.
        turn_with_leader: whether the offsets turn with the leader's heading (a
            formation) or stay as they were at the start (replaying the path).
        key: the swarm's key; frames without a valid tag (or, with a
            ``comms.wire.RunKey``, of another run) are dropped.
        await_keyframe: ignore symbols until a keyframe gives the stream's state
            (a new leader that took over mid-motion opens its stream with one).
        term: the term of the leader followed; frames of older terms are dropped.
        leader_slot: ``(2,)`` the followed leader's slot in the formation's frame
            (the first leader's is the origin).

    Attributes:
        times: the sample times received so far.
        leader_path: the leader's reconstructed displacement at each, ``(2,)`` each.
        slots: ``(T, k, 2)`` as a list: every robot's slot at each sample.
        slot: ``(k, 2)`` the latest slots; ``slot_velocity`` their velocity.
    """

    def __init__(
        self,
        robots: Sequence[int],
        codec: StarCodec,
        bus: Bus,
        leader_key: str,
        start_poses: ArrayLike,
        offsets: ArrayLike,
        pursuit: Sequence[PursuitConfig],
        turn_with_leader: bool = True,
        key: Key = None,
        await_keyframe: bool = False,
        term: int = 0,
        leader_slot: ArrayLike = (0.0, 0.0),
    ) -> None:
        self.robots = tuple(int(r) for r in robots)
        k = len(self.robots)
        self.start = np.asarray(start_poses, dtype=np.float64).reshape(k, 3).copy()
        self.offset = np.asarray(offsets, dtype=np.float64).reshape(k, 2).copy()
        self.leader_slot = np.asarray(leader_slot, dtype=np.float64).reshape(2).copy()
        if len(pursuit) != k:
            raise ValueError(f"{len(pursuit)} pursuit configs for {k} robots")
        self.pursuit = list(pursuit)
        self.gains = PursuitGains.stack(self.pursuit)
        self.active = np.ones(k, dtype=bool)
        self.term = term
        self.turn_with_leader = turn_with_leader
        self.inbox = Inbox(key, keys.sender)  # the key a frame comes on names its sender
        self.codec = codec
        self._sub = bus.subscribe(leader_key)
        self._drained = False
        self._stream = VerletStream()
        from agents import stream_kernels  # numba: loaded with the stream, not with the brains

        self._kernels = stream_kernels  # the slots' loop, every sample
        self._heading = 0.0
        self._path = (
            PathHeading()
        )  # the heading read from the stream's positions, once it has gone far enough
        self._frames()
        self._next_seq: int | None = None
        self.bad_payloads = 0
        self.stale = 0
        self.missed = 0
        self.reanchors = 0
        self._lost = await_keyframe
        self._awaiting = await_keyframe
        self.times: list[float] = []
        self.leader_path: list[NDArray[np.float64]] = []
        self.slots: list[NDArray[np.float64]] = []
        self.slot = np.zeros((k, 2))
        self.slot_velocity = np.zeros((k, 2))
        self.correction = np.zeros((k, 2))
        """``(k, 2)`` how far each slot is moved by what the robot sees of its leader (own frame)."""
        self.turn = np.zeros(k)
        """``(k,)`` how far each robot turns the formation in its own frame beyond the stream's heading:
        the turn between the stream's path and where it sees the robots on it (:meth:`see`)."""
        # Per row, when it last saw its leader (NaN: never) and the fit of its turn from its sightings:
        # made when the first sightings are taken, after the flock has drained (no robot joins then).
        self._seen_at: NDArray[np.float64] | None = None
        self._turns: SightedTurns | None = None
        self._queue = SightingQueue()  # the readings handed in this cycle, until flushed
        self._plan: SlotPlan | None = None  # a front handover's plan of the slots, and whose it is
        self._plan_leader = 0

    @property
    def curvature(self) -> float | None:
        """1/m, left positive: the curvature of the leader's path as its stream draws it now (its
        last arc if the stream stopped), ``None`` before the stream has gone far enough."""
        return self._path.curvature

    @property
    def dropped(self) -> int:
        """Messages dropped: malformed, forged, replayed, of an old term, or with a bad payload."""
        return sum(self.inbox.dropped.values()) + self.bad_payloads + self.stale

    def dropped_by_reason(self) -> Counter[str]:
        """What :attr:`dropped` counts, by reason: the inbox's, ``bad_payload`` and ``stale_term``."""
        counts = Counter(self.inbox.dropped)
        counts["bad_payload"] += self.bad_payloads
        counts["stale_term"] += self.stale
        return +counts

    @property
    def started(self) -> bool:
        """Whether anything has been drained yet (after that no robot may join)."""
        return self._drained

    def join(self, robot: int, start_pose: ArrayLike, offset: ArrayLike, pursuit: PursuitConfig) -> int:
        """Add a robot before anything is drained (it then starts in the very state the others do); its row.

        Raises:
            RuntimeError: the flock has drained already.
        """
        if self._drained:
            raise RuntimeError("a robot can only join a flock before it has drained anything")
        self.robots = (*self.robots, int(robot))
        self.start = np.vstack([self.start, np.asarray(start_pose, dtype=np.float64).reshape(1, 3)])
        self.offset = np.vstack([self.offset, np.asarray(offset, dtype=np.float64).reshape(1, 2)])
        self.pursuit.append(pursuit)
        self.gains = PursuitGains.stack(self.pursuit)
        self.active = np.append(self.active, True)
        self.slot = np.zeros((len(self.robots), 2))
        self.slot_velocity = np.zeros((len(self.robots), 2))
        self.correction = np.vstack([self.correction, np.zeros((1, 2))])
        self.turn = np.append(self.turn, 0.0)
        self._frames()
        return len(self.robots) - 1

    def leave(self, row: int) -> None:
        """The robot of ``row`` stops following this stream; with the last one gone, stop listening."""
        was_listening = self.active.any()
        self.active[row] = False
        if was_listening and not self.active.any():
            self.close()

    def receive(self) -> int:
        """Drain the bus and extend every slot's path; return how many samples arrived."""
        self._drained = True
        arrived = 0
        for message in self._sub.drain():
            frame = self.inbox.accept(message.payload, message.key)
            if frame is None:
                continue  # malformed, forged, replayed or misaddressed: counted by the inbox
            if frame.term < self.term:
                self.stale += 1  # a deposed leader's stream
                continue
            try:
                keyframe = decode_keyframe(frame) if frame.kind == Kind.KEYFRAME else None
                decoded = decode_symbols(frame, self.codec) if keyframe is None else None
            except ValueError:
                self.bad_payloads += 1
                continue
            if keyframe is not None:
                self._keyframe(keyframe)
                continue
            if self._next_seq is None and decoded.seq > 0:
                self._lost = True  # joined late: wait for a keyframe to anchor
            if self._next_seq is not None and decoded.seq > self._next_seq:
                self.missed += decoded.seq - self._next_seq
                self._lost = True
            self._next_seq = decoded.seq + 1
            if self._awaiting:
                continue
            last = self._stream.t
            for t, accel in zip(decoded.times, self.codec.decode(decoded.symbols).tolist(), strict=True):
                if last is not None and t <= last:
                    continue  # already covered by a keyframe taken over
                self._add_sample(t, accel)
                arrived += 1
        return arrived

    def _keyframe(self, keyframe: Keyframe) -> None:
        """Take over the leader's lossless integrator state if ours went wrong (or we just joined)."""
        if not self._lost:
            return
        last = self._stream.t
        if last is not None and keyframe.t < last:
            return  # older than what we have; the next one will do
        self._stream.restore(keyframe.t, keyframe.position, keyframe.velocity, keyframe.accel)
        self._path.restart()  # the stream may have jumped
        if self.turn_with_leader and math.hypot(*keyframe.velocity) > MOVING:
            self._heading = math.atan2(keyframe.velocity[1], keyframe.velocity[0])
        if self._awaiting and not self.slots:  # joined: a slot to track now, moving as the leader moves
            self._record(keyframe.t, np.asarray(keyframe.position, dtype=np.float64))
            vx, vy = (float(v) for v in keyframe.velocity)  # turned into each robot's frame
            c, s = self._own_cos, self._own_sin
            self.slot_velocity = np.column_stack([c * vx - s * vy, c * vy + s * vx])
        self._lost = self._awaiting = False
        self.reanchors += 1

    def follow_plan(self, plan: SlotPlan, leader: int) -> None:
        """From now on the slots are where ``plan`` puts them (a ``front`` handover's,
        :mod:`agents.reassign`), ``leader`` being the robot followed: each slot relative to the
        leader's moves as the plan says. Where each robot started stays its anchor in stream
        coordinates."""
        self._plan, self._plan_leader = plan, int(leader)

    def _frames(self) -> None:
        """What the start layout fixes: each slot relative to the leader's, and R(θ_start) per robot."""
        self._relative = self.offset - self.leader_slot  # o_i − o_L
        turn = self.start[:, 2]
        self._own_cos, self._own_sin = np.cos(turn), np.sin(turn)

    def _add_sample(self, t: float, accel: list[float]) -> None:
        last = self._stream.t
        position = self._stream.push(t, accel)
        vx, vy = self._stream.velocity.tolist()
        speed = math.hypot(vx, vy)
        if self.turn_with_leader and speed > MOVING:
            previous = self._heading
            turn = math.atan2(vy, vx) - self._heading
            turn = (turn + math.pi) % (2.0 * math.pi) - math.pi
            travel = speed * (t - last) if last is not None else HEADING_TRAVEL
            self._heading += turn * min(travel / HEADING_TRAVEL, 1.0)
            heading = self._path.update(position, speed, previous)
            if heading is not None:
                self._heading = heading
        self._record(t, position)

    def _record(self, t: float, position: NDArray[np.float64]) -> None:
        """Every slot, where the leader is at ``position`` (stream coordinates) at ``t``
        (:func:`agents.stream_kernels.slots`)."""
        relative = self._relative
        if self._plan is not None:
            slots = self._plan.offsets(t)
            self.leader_slot = slots[self._plan_leader]  # where the sightings expect the leader too
            relative = slots[list(self.robots)] - self.leader_slot
        px, py = position.tolist()
        last_x, last_y = self.leader_path[-1].tolist() if self.leader_path else (px, py)
        slot = np.empty_like(self.slot)
        self._kernels.slots(
            px,
            py,
            last_x,
            last_y,
            bool(self.leader_path),
            self._heading,
            self.turn,
            relative,
            self.offset,
            self.start,
            self._own_cos,
            self._own_sin,
            self.correction,
            slot,
        )
        if self.slots:
            self.slot_velocity = (slot - self.slot) / (t - self.times[-1])
        self.slot = slot
        self.times.append(t)
        self.leader_path.append(position)
        self.slots.append(slot)

    def see(self, row: int, now: float, seen: ArrayLike, slots: ArrayLike, tau: float) -> None:
        """Robot ``row`` sees robots at ``seen`` (``(m, 2)``, its own odometry frame) whose slots in the
        formation's frame are ``slots`` (``(m, 2)``; the leader's is the leader's slot): close the loop.

        Where the symbols put each of them now (the stream's position carried
        on at its velocity to ``now``, plus the slot, in this robot's frame)
        differs from where it is seen by what drifted: the leader's estimate,
        this robot's odometry, the codec (and, for a neighbour, its own error).
        The slot moves by the mean difference, low-passed over ``tau`` seconds
        (the sensor is noisy, the drifts are slow).

        A neighbour is not where its slot is but behind it, by the lag of its
        tracking (the stream's samples are up to a period old, and the
        controller trails a moving slot): some 2.5 cm at 0.5 m/s, more in a
        turn. Taken for this robot's drift it moved the ranks behind back by
        the ranks ahead's lags, added up rank after rank. A row whose slot is
        :data:`OWN` (NaN) is where this robot itself is (its odometry, as
        :meth:`queue_readings` places it): while its slot moves, a neighbour is expected
        as far behind its slot as this robot is behind its own (the robots
        track alike), and while it stands neighbours are left out (each stands
        where it stopped, within its stop radius of its slot, and what stands
        does not drift: the leader's sighting still counts). Without that row
        neighbours are taken as in their slots.

        Also left out, as not drift: everything while the stream has been
        silent for more than :data:`agents.sighting_kernels.SEEN_STALE_S` (its
        leader crashed: carried on at its velocity it runs away from the robot
        standing there), and a robot other than the leader seen more than
        :data:`agents.sighting_kernels.SEEN_GATE_M` from where the correction so
        far expects it (one rejoining after a reboot, or not yet in its slot, or
        this robot not yet in its own). While the stream moves, the sightings
        also fit the robot's turn (:mod:`agents.sighted_turn`).

        Taken at once, in the compiled pass :meth:`flush` runs for a whole cycle's readings. A robot's
        own readings come as ranges and bearings (:meth:`queue_readings`), placed before this pass
        (:func:`agents.sighting_kernels.place`). This entry, for sightings already placed, is kept for
        the correction's tests (tests/test_correction.py; tests/test_sightings.py against the numpy
        code it replaced): they say exactly where each robot is seen, not through a pose's cosines
        and sines, and the placing is tested on its own.
        """
        seen = np.asarray(seen, dtype=np.float64).reshape(-1, 2)
        slots = np.asarray(slots, dtype=np.float64).reshape(-1, 2)
        bounds = np.array([0, len(seen)], dtype=np.int64)
        rows, now, tau = np.array([row]), np.array([now], dtype=np.float64), np.array([tau], dtype=np.float64)
        self._take(rows, now, tau, bounds, seen, slots)

    def queue_readings(self, row: int, sightings: Sightings) -> NDArray[np.float64]:
        """Robot ``row``'s range-and-bearing readings of a cycle (:class:`agents.sightings.Sightings`
        says what they are): queue them, to be taken with the others' at :meth:`flush`.

        It closes its loop (:meth:`see`) on the leader it follows and on the robots whose slots are
        nearer the leader's than its own, the ranks ahead of it, and measures its own tracking lag by
        where its pose puts it (:func:`agents.sighting_kernels.place`).

        Returns ``(2,)``: its slot's correction, as it was, until the readings are taken; then
        as they left it. A row queued again before a flush first has the queue taken.
        """
        if row in self._queue:
            self.flush()
        into = self.correction[row].copy()
        self._queue.add(row, self.robots[row], sightings, into)
        return into

    def flush(self) -> None:
        """Take every reading queued since the last flush (:meth:`queue_readings`), all rows in one
        compiled pass: the same corrections, turns and slots, bit for bit, as taking each row's
        readings in turn (a row's correction reads and writes only its own row)."""
        if not len(self._queue):
            return
        taken = self._queue.take()
        self._take(taken.rows, taken.now, taken.tau, taken.bounds, taken.seen, taken.slots)
        for into, correction in zip(taken.into, self.correction[taken.rows], strict=True):
            into[:] = correction

    def _take(
        self,
        rows: NDArray[np.int64],
        now: NDArray[np.float64],
        tau: NDArray[np.float64],
        bounds: NDArray[np.int64],
        seen: NDArray[np.float64],
        slots: NDArray[np.float64],
    ) -> None:
        """Entry ``i``: robot ``rows[i]`` sees robots at ``seen`` in ``slots`` (rows
        ``bounds[i]:bounds[i + 1]``) at ``now[i]`` (:meth:`see`); ``rows`` distinct.

        What the correction reads of ``math.hypot`` (whether a row's slot moves, whether the
        stream does, how far it went since a row's last fit) is computed here, over the rows:
        CPython's own algorithm, which the compiled loop (the C library's) would not give to the
        last bit (:mod:`agents.sighting_kernels`)."""
        t = self._stream.t
        if t is None or self._awaiting:
            return
        from agents.sighting_kernels import see  # numba: loaded with the first sightings taken

        if self._turns is None:  # the first sightings: the flock has drained, no robot joins now
            self._seen_at, self._turns = np.full(len(self.robots), np.nan), SightedTurns(len(self.robots))
        turns = self._turns
        velocity = self._stream.velocity
        ahead = self._stream.position + velocity * np.maximum(now - t, 0.0)[:, None]
        turns.reserve(rows, np.diff(bounds))
        speeds = self.slot_velocity[rows].tolist()
        moving = np.array([math.hypot(vx, vy) > MOVING for vx, vy in speeds], dtype=np.bool_)
        see(
            rows,
            now,
            tau,
            ahead,
            turns.travel(rows, ahead),
            moving,
            bounds,
            seen,
            slots,
            t,
            math.hypot(*velocity) > MOVING,
            self._heading,
            self.leader_slot,
            self.start,
            self.offset,
            self._own_cos,
            self._own_sin,
            self.slot,
            self.slot_velocity,
            self.correction,
            self.turn,
            self._seen_at,
            turns.known,
            turns.sums,
            turns.count,
            turns.at,
        )

    def commands(self, poses: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Every robot's body twist towards its latest slot, ``(v, ω)`` each ``(k,)``.

        ``poses`` is ``(k, 3)``, the robots' own odometry. Before the first symbol
        they all stand still.
        """
        k = len(self.robots)
        if not self.slots:
            return np.zeros(k), np.zeros(k)
        return pursuit_commands(
            np.asarray(poses, dtype=np.float64).reshape(k, 3), self.slot, self.slot_velocity, self.gains
        )

    def close(self) -> None:
        """Stop listening."""
        self._sub.close()


class FlockSeat:
    """One robot of a flock seen on its own, with a single follower's interface (its row of the arrays).

    A robot's brain holds one when a computer hosts its follower in a shared flock
    (:class:`agents.hosting.FlockHost`, which drains the flock once a cycle,
    whichever seat asks); the simulator reads its hosted followers' rows through
    seats with no host, draining their flock itself.
    """

    def __init__(self, flock: FollowerFlock, row: int, host: FlockHost | None = None) -> None:
        self.flock = flock
        self.row = row
        self.robot = flock.robots[row]
        self.host = host

    def receive(self) -> None:
        """Have the flock drain its connection (through the host: once a cycle)."""
        if self.host is not None:
            self.host.drain(self.flock)
        else:
            self.flock.receive()

    def command(self, pose: ArrayLike) -> tuple[float, float]:
        """This robot's body twist towards its latest slot; stand still until the first symbol."""
        if not self.flock.slots:
            return 0.0, 0.0
        return pursuit_command(
            np.asarray(pose, dtype=np.float64),
            self.slot[0],
            self.slot_velocity[0],
            self.flock.pursuit[self.row],
        )

    def close(self) -> None:
        """This robot stops following the stream (a flock left empty is its host's no more)."""
        self.flock.leave(self.row)
        if self.host is not None and not self.flock.active.any():
            self.host.forget(self.flock)

    def see_robots(self, sightings: Sightings) -> NDArray[np.float64]:
        """This robot's range-and-bearing readings of a cycle, queued on its flock
        (:meth:`FollowerFlock.queue_readings`) and taken with the other seats' when the host flushes
        (:meth:`agents.hosting.FlockHost.flush`). Returns ``(2,)``, its slot's correction once they
        are taken."""
        return self.flock.queue_readings(self.row, sightings)

    @property
    def correction(self) -> NDArray[np.float64]:
        """``(1, 2)`` how far this robot's slot is moved by what it sees of its leader."""
        return self.flock.correction[self.row : self.row + 1]

    @property
    def times(self) -> list[float]:
        """The sample times received (shared by the flock)."""
        return self.flock.times

    @property
    def leader_path(self) -> list[NDArray[np.float64]]:
        """The leader's reconstructed displacement at each sample (shared by the flock)."""
        return self.flock.leader_path

    @property
    def slots(self) -> list[NDArray[np.float64]]:
        """The flock's slots at every sample received (all its robots')."""
        return self.flock.slots

    @property
    def slot(self) -> NDArray[np.float64]:
        """``(1, 2)`` this robot's latest slot."""
        return self.flock.slot[self.row : self.row + 1]

    @property
    def slot_velocity(self) -> NDArray[np.float64]:
        """``(1, 2)`` how fast this robot's slot moves."""
        return self.flock.slot_velocity[self.row : self.row + 1]

    @property
    def reference(self) -> list[NDArray[np.float64]]:
        """This robot's slot at every sample received, ``(2,)`` each."""
        return [slot[self.row] for slot in self.flock.slots]

    @property
    def dropped(self) -> int:
        """Messages its shared connection dropped."""
        return self.flock.dropped

    @property
    def missed(self) -> int:
        """Messages its shared connection missed."""
        return self.flock.missed
