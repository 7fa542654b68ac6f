"""One robot's whole brain, the same whether it runs inside the simulator or in its own process.

A :class:`RobotAgent` takes the robot's own sensor readings (its IMU samples,
its pose and velocity from odometry, its battery) and returns what its wheels
should do. The leader encodes its IMU samples and broadcasts them; a follower
rebuilds the leader's path from what arrives and tracks its slot. With
leadership on, the robot decides its role itself (:mod:`agents.role`): its own
elector says whether it leads and whom it follows, and as leader it hands over
on its own triggers. The leader's own driving (a route, a person walking) is
not the brain's business: it comes from outside.

Leadership is a role, not a place in the formation. Every robot keeps its
slot through every handover: slots are offsets in the formation's frame, and
every stream is in the formation's stream coordinates, fixed when the first
leader starts (:mod:`agents.flock`). A new leader opens its stream from its
own pose in those coordinates, which it knows from its odometry and the start
layout; the others keep their slots and only change whom they listen to.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.eightstar import StarCodec
from agents.election import LEADER, ElectionEvent
from agents.estimator import EstimatorConfig, LeaderEstimator
from agents.flock import FlockSeat
from agents.follower import FollowerBrain
from agents.formation import slot_positions
from agents.front import FrontHandover
from agents.hosting import FlockHost
from agents.leader import LeaderBrain, symbols_key
from agents.leadership_score import heading_offset
from agents.messages import SymbolMessage
from agents.path_heading import PathHeading
from agents.pursuit import PursuitConfig
from agents.role import HandoverPolicy, Role
from agents.sightings import Sightings
from comms import keys
from comms.bus import Bus
from comms.wire import RESERVED_SENDER, Frame, Inbox, Key, Kind, encode


@dataclass(frozen=True)
class AgentConfig:
    """Everything a robot's brain is told before it starts.

    Args:
        robot: its id.
        leader: the id of the robot that leads.
        swarm: the swarm's name (part of every key).
        codec: the codec the swarm agreed on.
        estimator: the leader's estimator settings.
        pursuit: the follower controller, with this robot's limits.
        period: the IMU sample period, seconds.
        start_pose: where it starts, in its own odometry frame (in its slot,
            facing the formation's way).
        slots: every robot's slot in the formation's frame, by id (the first
            leader's is the origin): mission data every robot has.
        turn_with_leader: whether the slot turns with the leader (see FollowerBrain).
        key: the swarm's key, or None; a run's brains get its ``comms.wire.RunKey``.
        keyframe_every: the leader sends a keyframe after this many samples.
        handover: with rotating leadership, when it hands over (``None``: the
            scenario's leader leads throughout).
        correction_tau: with a range-and-bearing sensor, how slowly its slot follows where it
            sees its leader, s (``None``: no correction, the paper's open loop).
        front_handover: a new leader takes the front slot and the others the nearest free ones
            (:mod:`agents.reassign`); ``False``: every robot keeps its slot (``keep``).
    """

    robot: int
    leader: int
    swarm: str
    codec: StarCodec
    estimator: EstimatorConfig
    pursuit: PursuitConfig
    period: float
    start_pose: tuple[float, float, float]
    slots: tuple[tuple[float, float], ...]
    turn_with_leader: bool = True
    key: Key = None
    keyframe_every: int = 10
    handover: HandoverPolicy | None = None
    correction_tau: float | None = None
    front_handover: bool = False

    @property
    def offset(self) -> tuple[float, float]:
        """Its own slot in the formation's frame at the start (where its odometry frame is anchored)."""
        return self.slots[self.robot]


ORDER = struct.Struct(">H")
"""A hand-over order's payload: the successor's id (the sender: the wire's ``RESERVED_SENDER``)."""


def _heading_step(curvature: float, slots: ArrayLike, successor: int, leader: int) -> float:
    """rad: how far the formation's frame turns if ``successor`` takes the lead from ``leader`` on an
    arc of ``curvature``: :func:`agents.leadership_score.heading_offset` of their two slots."""
    (sx, sy), (lx, ly) = (tuple(float(v) for v in slots[r]) for r in (successor, leader))
    return heading_offset(curvature, sx - lx, sy - ly)


def order_frame(successor: int, seq: int, t: float, key: Key = None, epoch: int = 0) -> bytes:
    """An operator's order to the leader: hand the lead to ``successor`` (``epoch``: the operator's)."""
    frame = Frame(Kind.COMMAND, 0, RESERVED_SENDER, seq, t, ORDER.pack(successor), epoch=epoch)
    return encode(frame, key)


class RobotAgent:
    """A robot's brain: IMU samples and odometry in, wheel commands and messages out.

    ``t0`` is when it boots: it calibrates its IMU standing still from then.
    A robot that ``rejoin``s after a reboot neither leads nor follows until
    told whom to follow (:meth:`follow`) or to lead (:meth:`lead`).

    Every robot runs its estimator from the start (it calibrates standing still
    with the others), so whichever robot is elected later can lead at once,
    with the velocity it has integrated itself.

    A robot hosted with others on one computer that hears the same frames
    (``host``) follows through a seat of a shared flock
    (:mod:`agents.hosting`) instead of a follower of its own, and its
    estimator's filters are rows of the host's bank instead of a bank of its
    own; it behaves the same, bit for bit.

    With ``config.handover`` set it runs its own :class:`agents.role.Role`,
    timed by ``rng``; a restart passes back what it kept on stable storage
    (``saved``: its term and vote) and a ``quiet`` time (see
    :class:`agents.election.Elector`). Call :meth:`decide` once per control cycle.
    """

    def __init__(
        self,
        config: AgentConfig,
        bus: Bus,
        t0: float = 0.0,
        rejoin: bool = False,
        host: FlockHost | None = None,
        rng: np.random.Generator | None = None,
        saved: tuple[int, int | None] = (0, None),
        quiet: float = 0.0,
    ) -> None:
        self.config = config
        self.host = host
        self.robot = config.robot
        self.bus = bus
        # It calibrates at rest from t0; a hosted one's filters are rows of its host's bank.
        self.estimator = (
            LeaderEstimator(config.estimator, t0)
            if host is None
            else host.estimator(config.robot, config.estimator, t0)
        )
        self.leader: LeaderBrain | None = None
        self.follower: FollowerBrain | FlockSeat | None = None
        self.term = 0
        self.following: int | None = None
        # Presence (a Zenoh liveliness token over Zenoh): it goes when the bus does.
        self._presence = bus.announce(keys.presence(config.swarm, config.robot))
        self._orders = bus.subscribe(keys.command(config.swarm, config.robot))
        self._order_inbox = Inbox(config.key, keys.sender)
        self._dropped: Counter[str] = Counter()  # what its followers of earlier leaders dropped
        self._odometry: tuple[float, NDArray[np.float64], NDArray[np.float64]] | None = None
        self._own_path: PathHeading | None = None  # as leader: the arc its own odometry draws
        # When its IMU last sampled: t, where it thought it was (pose), its odometry's reading, velocity.
        self._at_sample: (
            tuple[float, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None
        ) = None
        self._sample_pose_due = False  # its latest odometry reading came at an IMU sample (see on_odometry)
        self._correction = np.zeros(2)  # its slot's correction from sightings, kept across handovers
        # The mission's slots by id as one array (what its correction and its scores read), read only.
        self._mission_slots = np.array(config.slots, dtype=np.float64).reshape(-1, 2)
        self._mission_slots.setflags(write=False)
        # With front handovers: its plans of where every robot's slot is (agents.front).
        self.front = (
            FrontHandover(config.robot, bus, config.swarm, config.slots, config.leader, config.key)
            if config.front_handover
            else None
        )
        self.role: Role | None = None
        if config.handover is not None:
            if rng is None:
                raise ValueError("a robot with rotating leadership needs an rng to time its election")
            self.role = Role(
                config.robot,
                bus,
                config.swarm,
                config.handover,
                rng,
                config.key,
                range(len(config.slots)),
                config.leader,
                config.start_pose[:2],
                term=saved[0],
                voted_for=saved[1],
                quiet=quiet,
                host=None if host is None else host.elections,
                turn=self.turn_if_led,
            )
        if rejoin:
            return  # a reboot: it waits to hear who leads before it leads or follows
        if config.robot == config.leader:
            self.lead(0)
        else:
            self.follow(config.leader, 0, await_keyframe=False)

    @property
    def is_leader(self) -> bool:
        """Whether this robot leads."""
        return self.leader is not None

    def lead(self, term: int, t: float | None = None) -> None:
        """Take the lead in ``term`` at ``t``: open a stream from where the robot is, at the speed it has.

        Where it is and how fast it goes come from its odometry (:meth:`decide`)
        when it has had any; otherwise from its own estimate. With front
        handovers, a robot that takes over (``t`` given) re-forms the formation
        around itself (:class:`agents.front.FrontHandover`).
        """
        self._keep_sample_pose()
        self._stop_following()
        c = self.config
        if self.front is not None and t is not None:
            self.front.took_lead(t)
        self.following = None
        self.term = term
        self._own_path = PathHeading()
        self.leader = LeaderBrain(
            c.robot,
            c.codec,
            self.estimator,
            self.bus,
            c.swarm,
            c.period,
            key=c.key,
            term=term,
            keyframe_every=c.keyframe_every,
        )
        if self._odometry is None:
            self.leader.take_over(c.offset, 0.0)
        else:
            # From where it thought it was at its last IMU sample if it has one (its fused pose with
            # the odometry estimator): a stream's state is at its samples, and a follower's speed
            # between two samples is anything but steady.
            t, odometry, velocity = self._odometry
            t, pose, odometry, velocity = self._at_sample or (t, self.pose, odometry, velocity)
            position, heading = self.stream_pose(pose)
            self.leader.take_over(position, heading, velocity, t, odometry)

    def slots(self, t: float) -> NDArray[np.float64]:
        """Every robot's slot in the formation's frame at ``t``, by id, ``(n, 2)``: the mission's
        (read only), unless a front handover's plan moves them (:class:`agents.front.FrontHandover`)."""
        return self._mission_slots if self.front is None else self.front.plan.offsets(t)

    def lead_slot(self, t: float) -> tuple[float, float]:
        """Its slot in the formation's frame at ``t``: where its driver (a route, a person) should put
        it relative to the formation's reference point (:meth:`slots`)."""
        return tuple(float(v) for v in self.slots(t)[self.robot])

    def stream_pose(self, pose: ArrayLike) -> tuple[NDArray[np.float64], float]:
        """Where odometry ``pose`` ``(x, y, θ)`` is in the formation's stream coordinates.

        It started in its slot ``o`` facing the formation's way (heading 0 in
        stream coordinates) at ``start_pose`` of its odometry frame, so a pose
        ``(x, y, θ)`` of its odometry is ``o + R(−θ₀)·((x, y) − start)``, ``θ − θ₀``.
        """
        x0, y0, th0 = self.config.start_pose
        c, s = math.cos(th0), math.sin(th0)
        dx, dy = float(pose[0]) - x0, float(pose[1]) - y0
        ox, oy = self.config.offset
        return np.array([ox + c * dx + s * dy, oy - s * dx + c * dy]), float(pose[2]) - th0

    def turn_if_led(self) -> float:
        """rad: how far the formation's frame would turn if this robot took the lead now.

        Its slots turn with the leader's heading, and in a bend robots in other
        ranks head otherwise (:func:`agents.leadership_score.heading_offset`): from
        the curvature of the stream of the leader it follows (the last it drew,
        if that leader went silent) and the two slots. 0 while it follows no one
        or the stream has no arc yet.
        """
        follower, leader = self.follower, self.following
        if follower is None or leader is None or self._odometry is None:
            return 0.0
        curvature = follower.flock.curvature
        if curvature is None:
            return 0.0
        return _heading_step(curvature, self.slots(self._odometry[0]), self.robot, leader)

    def follow(self, leader: int, term: int, await_keyframe: bool = True) -> None:
        """Follow ``leader`` (serving ``term``) in this robot's own slot; frames of an older term are dropped.

        ``await_keyframe``: wait for the leader's next keyframe before taking
        its symbols (a stream joined mid-way).
        """
        self._stop_following()
        self.leader = None
        self.following = leader
        c = self.config
        self.term = term
        leader_slot = c.slots[leader]
        if self.host is not None:
            self.follower = self.host.seat(
                c.robot,
                symbols_key(c.swarm, leader),
                term,
                c.start_pose,
                c.offset,
                c.pursuit,
                await_keyframe,
                leader_slot,
            )
        else:
            self.follower = FollowerBrain(
                c.robot,
                c.codec,
                self.bus,
                symbols_key(c.swarm, leader),
                c.start_pose,
                c.offset,
                c.pursuit,
                turn_with_leader=c.turn_with_leader,
                key=c.key,
                await_keyframe=await_keyframe,
                term=term,
                leader_slot=leader_slot,
            )
        self.follower.correction[0] = self._correction  # what it learnt of its own drift goes on
        if self.front is not None:
            self.follower.flock.follow_plan(self.front.plan, leader)  # the new leader's, once heard

    def on_range_bearing(
        self, t: float, targets: ArrayLike, distances: ArrayLike, bearings: ArrayLike
    ) -> None:
        """One cycle of its range-and-bearing sensor: robots ``targets`` at ``distances`` m, ``bearings`` rad.

        A follower closes the loop on what it sees (:meth:`agents.flock.FollowerFlock.see`):
        the leader it follows, and the robots whose slots are nearer the
        leader's than its own (the ranks ahead of it, which see the leader or
        ranks ahead of them in turn; a rank behind would feed its own error
        back). Without ``config.correction_tau`` readings are not used. It hands them on as one
        :class:`agents.sightings.Sightings`, with where it thinks it is (:attr:`pose`), whom it
        follows and the slots (:meth:`slots`).

        A hosted follower (a seat of its host's flock) hands them to its host, which takes a
        cycle's readings of all its robots together when flushed
        (:meth:`agents.hosting.FlockHost.flush`); its correction, kept across handovers, is then
        as they left it.
        """
        tau = self.config.correction_tau
        follower, leader = self.follower, self.following
        if tau is None or follower is None or leader is None or self._odometry is None:
            return
        self._correction = follower.see_robots(
            Sightings(t, self.pose, leader, self.slots(t), targets, distances, bearings, tau)
        )

    @property
    def pose(self) -> NDArray[np.float64] | None:
        """Where it thinks it is, ``(x, y, θ)`` in its odometry frame: what it tracks its slot from.

        With the ``odometry`` estimator its wheels' travel along its gyro's heading
        (:meth:`agents.estimator.LeaderEstimator.own_pose`), otherwise its odometry's
        reading; ``None`` before any odometry.
        """
        own = self.estimator.own_pose()
        if own is not None:
            return own
        return None if self._odometry is None else self._odometry[1]

    @property
    def reads_odometry_every_cycle(self) -> bool:
        """Whether its brain uses every odometry reading, not only the one it decides from and the one
        at its IMU samples (a new leader's stream opens there): it fuses odometry with its gyro
        (``estimator.mode`` ``odometry``), or places its sightings by its pose (``correction_tau``)."""
        return self.config.estimator.mode == "odometry" or self.config.correction_tau is not None

    def on_odometry(self, t: float, pose: ArrayLike, velocity_body: ArrayLike) -> None:
        """Take a reading of its wheel odometry: ``(x, y, θ)`` and ``(forward, left)`` m/s, at ``t``.

        A reading at its latest IMU sample is where a stream it opens would start (:meth:`lead`);
        the pose it then thinks it has is kept at its next reading or sample, or when it leads,
        whichever comes first: its estimate is unchanged until then, and a hosted brain's reading
        is staged on its host's bank (:mod:`agents.hosting`), which takes every brain's at once if
        nothing reads a pose in between.
        """
        self._keep_sample_pose()
        # Copies: a caller may hand in views of arrays it goes on updating (a simulator's poses).
        self._odometry = (t, np.array(pose, dtype=np.float64), np.array(velocity_body, dtype=np.float64))
        self.estimator.push_odometry(t, self._odometry[1], float(self._odometry[2][0]))
        sampled = self.estimator.last_sample
        self._sample_pose_due = sampled is not None and abs(sampled - t) < 1e-9

    def _keep_sample_pose(self) -> None:
        """If its latest odometry reading came at an IMU sample, keep where it thought it was then,
        before its estimate moves on (:meth:`on_odometry`)."""
        if self._sample_pose_due:
            self._sample_pose_due = False
            t, odometry, velocity = self._odometry
            self._at_sample = (t, self.pose.copy(), odometry, velocity)

    def decide(
        self, t: float, battery: float, pose: ArrayLike, velocity_body: ArrayLike
    ) -> list[ElectionEvent]:
        """One control cycle: its odometry (:meth:`on_odometry`), then its own leadership: lead,
        follow, or hand over, as its elector says.

        Args:
            t: now, seconds.
            battery: its charge, a fraction.
            pose: ``(x, y, θ)`` from its odometry, in its odometry frame.
            velocity_body: ``(forward, left)`` from its odometry, m/s.

        Returns:
            What its elector did, for the robot's event log.
        """
        self.on_odometry(t, pose, velocity_body)
        ordered = self.orders()
        role = self.role
        if role is None:
            return []
        events = role.tick(t, battery, self.pose[:2])
        elector = role.elector
        if elector.role == LEADER:
            if not self.is_leader:
                self.lead(elector.term, t)
            self.leader.term = self.term = elector.term
            if self.front is not None:
                everyone = len(role.members | {self.robot}) == len(role.roster)
                events += self.front.lead(t, self.term, everyone, role.settled(t))
                if self.front.moving(t):  # a planned handover waits while the formation re-forms
                    role.defer(ordered)
                    return events
            curvature = self._follow_own_arc()
            turns = None if curvature is None else (lambda: self._turns_if_led(t, curvature))
            return events + role.plan(t, battery, ordered, self._goal_distances(t), turns)
        if self.front is not None:
            plan = self.front.follow(self.following, self.term)
            if plan is not None and self.follower is not None:
                self.follower.flock.follow_plan(plan, self.following)
        if self.is_leader:
            self.leader = None  # deposed or stepped down: never another symbol in its old term
            self._own_path = None
        leader = elector.leader
        if (
            leader is not None
            and leader != self.robot
            and leader in role.members
            and self.following != leader
        ):
            self.follow(leader, elector.term)
        return events

    def _follow_own_arc(self) -> float | None:
        """As leader, every cycle: 1/m, the curvature of the arc its own odometry draws
        (:class:`agents.path_heading.PathHeading`, as a follower reads its leader's stream);
        ``None`` until it has travelled enough to read one."""
        if self._own_path is None or self._odometry is None:
            return None
        pose, speed = self.pose, float(self._odometry[2][0])
        self._own_path.update(pose[:2], speed, float(pose[2]))
        return self._own_path.curvature

    def _turns_if_led(self, t: float, curvature: float) -> dict[int, float]:
        """As leader on an arc of ``curvature``: rad, for each present robot, how far the formation's
        frame would turn if it took the lead now (:func:`agents.leadership_score.heading_offset` of
        its slot from this one's). Asked only when a handover is due (a thousand robots' worth
        would cost every cycle)."""
        slots = self.slots(t)
        return {
            robot: _heading_step(curvature, slots, robot, self.robot)
            for robot in self.role.members
            if robot != self.robot
        }

    def _goal_distances(self, t: float) -> dict[int, float] | None:
        """Each present robot's distance to the goal, where the formation puts it around this leader."""
        goal = self.role.policy.goal
        if goal is None:
            return None
        x, y, th = (float(v) for v in self.pose)
        slots = np.asarray(self.slots(t), dtype=np.float64)
        own = slots[self.robot]
        distances = {}
        for robot in self.role.members | {self.robot}:
            where = slot_positions((x, y), th, slots[robot] - own)
            distances[robot] = math.hypot(where[0] - goal[0], where[1] - goal[1])
        return distances

    def _stop_following(self) -> None:
        if self.follower is not None:
            if self.follower.flock is self.follower:  # its own (a hosted seat's flock is its host's)
                self._dropped += self.follower.dropped_by_reason()
            self.follower.close()
            self.follower = None

    @property
    def stable_storage(self) -> tuple[int, int | None]:
        """What the robot keeps on stable storage across a crash: its term and its vote (Raft asks it)."""
        return self.role.elector.saved if self.role is not None else (0, None)

    def dropped_by_reason(self) -> Counter[str]:
        """Everything this brain dropped as hostile or stale, by reason, since it booted.

        Its orders' inbox, its own followers' (not a hosted seat's: that is its
        host's), its connection's (``comms.bus.Bus.dropped``), and its role's:
        its elector's and the presence tokens of robots the mission does not have.
        """
        counts = self._dropped + self._order_inbox.dropped + self.bus.dropped()
        if self.front is not None:
            counts += self.front.dropped_by_reason()
        follower = self.follower
        if follower is not None and follower.flock is follower:
            counts += follower.dropped_by_reason()
        if self.role is not None:
            counts += self.role.elector.inbox.dropped
            counts["unknown_presence"] += self.role.unknown_presence
        return +counts

    def orders(self) -> list[int]:
        """Hand-over orders addressed to this robot since the last call: the successors named.

        An operator sends a ``COMMAND`` frame whose payload is the
        successor's id (``u16``) on ``comms.keys.command(swarm, robot)``, with
        the reserved sender id; it only means something to the robot that leads.
        Malformed, forged, replayed or misaddressed orders are dropped and counted
        by the inbox.
        """
        named = []
        for message in self._orders.drain():
            frame = self._order_inbox.accept(message.payload, message.key)
            if frame is None:
                continue
            if frame.kind == Kind.COMMAND and len(frame.payload) == ORDER.size:
                named.append(ORDER.unpack(frame.payload)[0])
            else:
                self._order_inbox.dropped["bad_payload"] += 1
        return named

    def on_imu(self, t: float, accel_body: ArrayLike, gyro_z: float = math.nan) -> None:
        """Take one of this robot's IMU samples."""
        self._keep_sample_pose()
        if self.leader is not None:
            self.leader.on_imu(t, accel_body, gyro_z)
        else:
            self.estimator.push(t, accel_body, gyro_z)

    def tracking(self) -> FollowerBrain | FlockSeat | None:
        """Read the bus; the follower whose slot the wheels should track now, if any.

        ``None`` for a leader (driven from outside), for a robot that is not yet
        told whom to follow (after a reboot), while its IMU calibrates at rest
        (at start, after a reboot), and before the first symbol arrives: then
        the wheels stand still. A simulator hosting many robots batches the
        trackers' pursuit (:func:`agents.pursuit.pursuit_commands`).
        """
        if self.leader is not None or self.follower is None:
            return None
        self.follower.receive()
        if self.estimator.calibrating or not self.follower.slots:
            return None
        return self.follower

    def command(self) -> tuple[float, float] | None:
        """Read the bus and return the wheel command towards its slot from where it thinks it is
        (:attr:`pose`); ``None`` for a leader, which is driven from outside."""
        if self.leader is not None:
            return None
        follower = self.tracking()
        if follower is None or self.pose is None:
            return 0.0, 0.0
        return follower.command(self.pose)

    def publish(self) -> SymbolMessage | None:
        """Send what the leader sampled this tick; the message sent, if any."""
        return self.leader.tick() if self.leader is not None else None

    def close(self) -> None:
        """Stop listening and close the bus."""
        self._stop_following()
        self.leader = None
        if self.role is not None:
            self.role.close()
        self.bus.close()
