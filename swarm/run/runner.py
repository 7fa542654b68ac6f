"""Running a scenario: world, IMUs, leader and follower brains over a bus, log, metrics.

One tick of the loop, every ``dt``:

1. each follower drains the bus and extends its reference; every robot gets a
   command (the leader from its motion source, after its warm-up at rest);
2. the world steps the physics;
3. the IMUs sample whoever is due; the leader's samples go through its
   estimator and encoder, and the symbols of this tick are published (the
   followers read them on the next tick, as over a real link).

Followers that hear the same frames (no faulty links) are hosted together,
one connection and one decoded stream: all of them in one
:class:`agents.flock.FollowerFlock` when leadership is off, each group that
starts following a leader together in one when it is on
(:mod:`agents.hosting`). The pursuit (a compiled loop over the robots,
:mod:`agents.pursuit_kernels`) is one call a tick on the rows of the flock hosted
without leadership, and one for every other follower (the seats of the flocks
hosted with it, the brains of their own). The world, the leader's motion and the
IMUs are the scenario's :class:`swarm.sim.plant.Plant`.

All randomness comes from one generator seeded by the scenario (or
``--seed``). The truth is recorded at every leader sample, which is when
the errors are measured (see :mod:`swarm.run.metrics`).
"""

from __future__ import annotations

import json
import math
import secrets
import signal
import sys
import threading
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np
from numpy.typing import NDArray

from agents.estimator import OwnPoses
from agents.flock import FlockSeat, FollowerFlock
from agents.follower import FollowerBrain
from agents.hosting import FlockHost
from agents.leader import symbols_key
from agents.pursuit import PursuitGains, pursuit_commands
from agents.reassign import SlotPlan
from agents.robot import RobotAgent
from agents.sightings import Sightings
from comms.bus import Bus, LocalNetwork
from comms.faults import FaultSpec, FaultyBus, robot_from_key
from comms.wire import RunKey, authenticated
from comms.zenoh_bus import ZenohNetwork
from swarm.run.indexing import as_rows
from swarm.run.leadership import Leadership
from swarm.run.metrics import (
    base_report,
    dropped_report,
    formation_errors,
    leadership_metrics,
    odometry_report,
    run_metrics,
)
from swarm.scenario.configs import agent_configs, scene_of
from swarm.scenario.spec import Scenario, zenoh_config
from swarm.sim.plant import Plant, odometry_readout, range_bearing_sensors, with_overrides
from swarm.sim.range_bearing import RangeBearingReadings

if TYPE_CHECKING:
    from swarm.log.live import LiveView
    from swarm.log.runlog import RunLog
    from swarm.sim.imu import ImuSamples

DROP_EVENTS_S = 1.0
"""Simulated seconds between two looks at what the robots dropped (``dropped`` events)."""

TRACE_ROWS = 4096
"""Most leader samples the trace makes room for at the start (a shipped run has a few hundred)."""

OPEN_WARNING = (
    "{who}: WARNING: comms.key is empty, so this swarm is open to anyone on the network: any Zenoh "
    "session that reaches it can forge frames, depose the leader and steer the robots. Set comms.key "
    "(the same secret in every process) to authenticate every frame."
)


def warn_open(who: str) -> None:
    """Say on stderr, plainly, that a keyless swarm over a network is anyone's (``who``: the command)."""
    print(OPEN_WARNING.format(who=who), file=sys.stderr, flush=True)


@dataclass(frozen=True)
class FollowerView:
    """One follower brain of a run, as those who read it (the env, the benches) need it.

    A brain is a :class:`agents.flock.FollowerFlock`: a robot's own follower is a
    flock of one; followers the run hosts together share one.

    Attributes:
        brain: the flock.
        rows: its rows this view covers (a slice: a view to index by, not a gather).
        robots: the robots of those rows (a slice where they are consecutive).
        ready: whether they may drive yet (the robot's IMU has calibrated).
    """

    brain: FollowerFlock
    rows: slice
    robots: slice | NDArray[np.intp]
    ready: bool


class Trace:
    """What the run recorded at every leader sample, for metrics and plots, in preallocated arrays.

    A run knows how many leader samples it will see (one per IMU period, give
    or take the handovers), so every row is written in place instead of a list
    of small arrays being stacked at the end; should a run see more (a new
    leader samples out of step with the old one), the arrays double.

    Args:
        n: robots.
        capacity: leader samples to make room for.
        odometry: whether to record the poses the brains had (modelled odometry).
    """

    def __init__(self, n: int, capacity: int, odometry: bool = False) -> None:
        capacity = max(1, capacity)
        self.size = 0
        self._t = np.empty(capacity)
        self._poses = np.empty((capacity, n, 3))
        self._estimate = np.empty((capacity, 2))
        self._leaders = np.empty(capacity, dtype=np.int64)
        self._offsets = np.empty((capacity, n, 2))
        self._alive = np.empty((capacity, n), dtype=bool)
        self._odometry = np.empty((capacity, n, 3)) if odometry else None

    def record(
        self,
        t: float,
        poses: NDArray[np.float64],
        estimate: NDArray[np.float64],
        leader: int,
        offsets: NDArray[np.float64],
        alive: NDArray[np.bool_],
        odometry: NDArray[np.float64] | None = None,
    ) -> None:
        """One leader sample: the truth ``(n, 3)``, the leader's estimate ``(2,)``, who led, the
        slots ``(n, 2)``, who was up ``(n,)`` and, if recorded, the brains' odometry ``(n, 3)``."""
        if self.size == len(self._t):
            self._grow()
        k = self.size
        self._t[k] = t
        self._poses[k] = poses
        self._estimate[k] = estimate
        self._leaders[k] = leader
        self._offsets[k] = offsets
        self._alive[k] = alive
        if self._odometry is not None:
            self._odometry[k] = odometry
        self.size = k + 1

    def _grow(self) -> None:
        """Double every array, keeping the rows recorded."""
        for name in ("_t", "_poses", "_estimate", "_leaders", "_offsets", "_alive", "_odometry"):
            old = getattr(self, name)
            if old is not None:
                new = np.empty((2 * len(old), *old.shape[1:]), dtype=old.dtype)
                new[: len(old)] = old
                setattr(self, name, new)

    @property
    def t(self) -> NDArray[np.float64]:
        """``(T,)`` the leader's sample times."""
        return self._t[: self.size]

    @property
    def poses(self) -> NDArray[np.float64]:
        """``(T, n, 3)`` every robot's true pose."""
        return self._poses[: self.size]

    @property
    def estimate(self) -> NDArray[np.float64]:
        """``(T, 2)`` the leader's estimate of its position, in its start frame."""
        return self._estimate[: self.size]

    @property
    def leaders(self) -> NDArray[np.int64]:
        """``(T,)`` who led at each sample."""
        return self._leaders[: self.size]

    @property
    def offsets(self) -> NDArray[np.float64]:
        """``(T, n, 2)`` every robot's slot in the formation's frame."""
        return self._offsets[: self.size]

    @property
    def alive(self) -> NDArray[np.bool_]:
        """``(T, n)`` who was up."""
        return self._alive[: self.size]

    @property
    def odometry(self) -> NDArray[np.float64] | None:
        """``(T, n, 3)`` the poses the brains had, if recorded."""
        return None if self._odometry is None else self._odometry[: self.size]

    def arrays(self) -> tuple[NDArray, NDArray, NDArray]:
        """``(t (T,), poses (T, n, 3), leader estimate (T, 2))``."""
        return self.t, self.poses, self.estimate


class Run:
    """A scenario built and ready to step; :meth:`execute` runs it to the end.

    Args:
        scenario: what to run.
        out: where :func:`execute` writes.
        seed: instead of the scenario's.
        duration: instead of the scenario's, seconds.
        host_followers: let followers that see the same frames (no faulty link)
            share one host: one :class:`agents.flock.FollowerFlock` for all without
            leadership, one per group that starts following together with it
            (:mod:`agents.hosting`); ``False`` gives every robot its own follower
            and connection, with the same result.
    """

    def __init__(
        self,
        scenario: Scenario,
        out: Path,
        seed: int | None = None,
        duration: float | None = None,
        host_followers: bool = True,
    ):
        self.scenario = sc = with_overrides(scenario, seed, duration)
        self.out = Path(out)
        self.rng = np.random.Generator(np.random.PCG64(sc.seed))
        self.plant = plant = Plant(sc, self.rng)
        self.n, self.lead = plant.n, sc.leader.robot
        self.world, self.motion, self.imu = plant.world, plant.motion, plant.imu
        self.poses0, self.offsets = plant.poses0, plant.offsets
        # Lockstep: what a robot publishes in a tick is read in the next, on either transport.
        if sc.comms.transport == "zenoh":
            self.network = ZenohNetwork(zenoh_config(sc), lockstep=True)
        else:
            self.network = LocalNetwork(lockstep=True)
        self.run_id = secrets.randbits(64)  # not from rng: a rerun of the same seed is another run
        """This run's id: every frame carries it, and frames of other runs are dropped (``comms.wire``)."""
        self.key = RunKey.of(sc.comms.key, self.run_id)
        # Each robot's election is timed by a generator of its own, spawned from the run's (a reboot
        # goes on with it).
        self._role_rngs = self.rng.spawn(self.n) if sc.leadership.enabled else None

        # What each brain knows of its own pose: the truth, or modelled wheel odometry (drawn from a
        # generator spawned after the others, so that perfect odometry leaves a run as it was).
        def spawned() -> np.random.Generator:  # spawned only where there is a model or a sensor
            return self.rng.spawn(1)[0]

        self.odometry = odometry_readout(sc, self.world, self.poses0, spawned)
        # The range-and-bearing sensors, read only when the followers close the loop with them.
        self.sensors = range_bearing_sensors(sc, self.world, spawned)
        self.readings: RangeBearingReadings | None = None
        self.configs = [
            replace(c, key=self.key) for c in agent_configs(sc, self.world.fleet, self.poses0, self.offsets)
        ]
        self._dropped_before: dict[int, Counter[str]] = {}  # what earlier boots of a robot dropped
        self._reported_drops: dict[int | None, Counter[str]] = {}  # the counts the last drop events had
        self._next_drop_check = DROP_EVENTS_S
        # Robots that see the same frames (no faulty link) share one host and one connection for
        # their followers: without leadership one flock for all (agents.flock), with it one flock
        # per group that starts following together (agents.hosting).
        shareable = host_followers and sc.comms.faults == FaultSpec.none()
        hosted = self._others() if shareable and not sc.leadership.enabled else []
        # Hosted robots that fuse their odometry with their gyro keep their own poses in one bank
        # (agents.estimator.OwnPoses); a robot without wheel odometry (a person) keeps a brain.
        fusing = [i for i in hosted if self.configs[i].estimator.mode == "odometry"]
        if fusing and len(fusing) < len(hosted):
            hosted = fusing
        self._own = OwnPoses(len(hosted), self.configs[hosted[0]].estimator) if fusing else None
        first = self.configs[0]
        # In process the host also hosts the robots' electors (agents.election.ElectionHost); over Zenoh
        # each keeps its own subscription, so that what the transport drops is counted per robot.
        elections = sc.swarm if sc.comms.transport == "local" else None
        # Its electors' host takes the heartbeats that only renew a follower's lease, where the brain's
        # decision at one would do nothing more: no goal in its score, no front handover's plans to read.
        idle = not first.front_handover and (first.handover is None or first.handover.goal is None)
        self.host = (
            FlockHost(self.network.connect(), first.codec, first.turn_with_leader, first.key, elections, idle)
            if shareable and sc.leadership.enabled
            else None
        )
        self.samples = None  # the IMU samples of the last tick
        self.agents: dict[int, RobotAgent] = {}
        self._calibrated = np.zeros(self.n, dtype=bool)  # a brain whose IMU is known to have calibrated
        for c in self.configs:
            if c.robot not in hosted:
                self.agents[c.robot] = self.boot(c.robot)
        self._odometry_every_cycle = any(agent.reads_odometry_every_cycle for agent in self.agents.values())
        self._flock_bus: Bus | None = None
        self.flock = self._flock(hosted) if hosted else None
        self._gains = PursuitGains.stack([c.pursuit for c in self.configs])
        self._hosted = np.array(hosted, dtype=np.intp)
        # Their rows of the run's arrays, to index by: a slice when consecutive (they usually are), so
        # a view, not a gather.
        self._hosted_rows = as_rows(self._hosted)
        # The hosted flock as follower_brains() lists it: one brain, all its rows, for the whole run.
        self._hosted_brain = (
            None
            if self.flock is None
            else FollowerView(self.flock, slice(0, len(hosted)), self._hosted_rows, True)
        )
        self._has_brain = np.isin(np.arange(self.n), hosted, invert=True)
        self._row_of = np.full(self.n, -1, dtype=np.intp)  # a hosted robot's row in the flock and the bank
        self._row_of[self._hosted] = np.arange(len(hosted))
        self.followers: list[FollowerBrain | FlockSeat] = [
            agent.follower for agent in self.agents.values() if agent.follower is not None
        ]
        if self.flock is not None:
            self.followers += [FlockSeat(self.flock, row) for row in range(len(hosted))]
        self._everyone = np.ones(self.n, dtype=bool)
        # One leader sample an IMU period (and one more for a handover's): the trace's rows, up to
        # TRACE_ROWS to start with (an environment's run may last days; it doubles as it fills).
        samples = math.ceil(sc.duration / self.configs[0].period) + 2
        self.trace = Trace(self.n, min(samples, TRACE_ROWS), odometry=self.odometry.model is not None)
        self.events: list[dict] = []
        self.leadership = Leadership(self) if sc.leadership.enabled else None
        # Where the slots are: the mission's, or with front handovers the plan the leader of the moment
        # announced (agents.reassign), what the formation error is measured against.
        self.formation = SlotPlan.fixed(self.offsets)
        if sc.comms.transport == "zenoh" and not authenticated(self.key):
            warn_open("swarm run")  # once the swarm is up: a run that fails to start says only why

    def boot(
        self, robot: int, t0: float = 0.0, rejoin: bool = False, saved: tuple[int, int | None] = (0, None)
    ) -> RobotAgent:
        """Robot ``robot``'s brain, booting at ``t0`` on its own bus (on the run's host, if it has one).

        ``saved`` is what a rebooting robot kept on stable storage (its term and
        vote). A brain it had before (a reboot) keeps counting in :meth:`dropped`.
        """
        old = self.agents.get(robot)
        if old is not None:
            self._dropped_before[robot] = self._dropped_before.get(robot, Counter()) + old.dropped_by_reason()
        rng = None if self._role_rngs is None else self._role_rngs[robot]
        self._calibrated[robot] = False  # a new brain calibrates anew
        return RobotAgent(
            self.configs[robot], self._bus(robot), t0=t0, rejoin=rejoin, host=self.host, rng=rng, saved=saved
        )

    def dropped(self) -> tuple[dict[int, Counter[str]], Counter[str]]:
        """What the run dropped as hostile or stale, by reason: per robot, and on its shared connections.

        A robot's count is its brain's (every boot's), its elector's and its
        connection's; the shared ones are the hosted followers' common
        connection and the operator's (an unknown robot's presence, say).
        """
        robots = {i: Counter(self._dropped_before.get(i, ())) for i in range(self.n)}
        for i, agent in self.agents.items():
            robots[i] += agent.dropped_by_reason()
        shared: Counter[str] = Counter()
        if self.host is not None:
            shared += self.host.dropped_by_reason()
        if self.flock is not None:
            shared += self.flock.dropped_by_reason() + self._flock_bus.dropped()
        if self.leadership is not None:
            shared += self.leadership.dropped()
        return robots, shared

    def current_followers(self) -> list[FollowerBrain | FlockSeat]:
        """Every robot's follower brain now: a handover gives the robots new ones (a leader none).

        :attr:`followers` are the brains the run booted with; these are the ones
        that follow at this moment, whose references the log and the plot show.
        """
        followers = [agent.follower for agent in self.agents.values() if agent.follower is not None]
        if self.flock is not None:
            followers += [FlockSeat(self.flock, row) for row in range(len(self._hosted))]
        return followers

    def follower_brains(self) -> list[FollowerView]:
        """Every follower brain of the run, once each (:class:`FollowerView`).

        A hosted flock is listed with all its rows (leadership off); with
        leadership on, each robot's seat is a row of a shared flock
        (:mod:`agents.hosting`), listed as its own view.
        """
        brains = []
        for agent in self.agents.values():
            follower = agent.follower
            if follower is None:
                continue
            row, robot, ready = follower.row, agent.robot, not agent.estimator.calibrating
            brains.append(FollowerView(follower.flock, slice(row, row + 1), slice(robot, robot + 1), ready))
        if self._hosted_brain is not None:
            brains.append(self._hosted_brain)
        return brains

    def _others(self) -> list[int]:
        """Every robot but the scenario's leader."""
        return [i for i in range(self.n) if i != self.lead]

    def _flock(self, robots: list[int]) -> FollowerFlock:
        """The hosted followers' brains, on one connection, as :meth:`RobotAgent.follow` would set each up."""
        c = self.configs
        first = c[robots[0]]
        self._flock_bus = self.network.connect()
        return FollowerFlock(
            robots,
            first.codec,
            self._flock_bus,
            symbols_key(first.swarm, self.lead),
            [c[i].start_pose for i in robots],
            [c[i].offset for i in robots],
            [c[i].pursuit for i in robots],
            turn_with_leader=first.turn_with_leader,
            key=first.key,
        )

    def _bus(self, robot: int) -> Bus:
        """Robot ``robot``'s connection, behind the scenario's faults if it has any."""
        bus = self.network.connect()
        faults = self.scenario.comms.faults
        if faults == FaultSpec.none():
            return bus
        return FaultyBus(bus, robot, faults, self.scenario.seed, lambda: self.world.t, robot_from_key)

    @property
    def current_leader(self) -> int | None:
        """Who leads now (``None`` between a leader's crash and the next election)."""
        if self.leadership is None:
            return self.lead
        return self.leadership.current

    def step(
        self, drive: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]] | None = None
    ) -> None:
        """One tick: leadership, receive, command, physics, sense, publish.

        Args:
            drive: ``(v, omega, mask)``, each ``(n,)``: the robots where ``mask`` is
                true are driven at ``(v, omega)`` instead of by their brain or the
                leader's motion source (a policy's actions, for the environment).
                Their brains still receive, reconstruct and sense; only their
                wheel commands are replaced (a crashed robot stays still). The
                fleet's limits still apply.
        """
        world = self.world
        if self.host is not None:
            self.host.next_cycle()
        self.events = self._leadership(world.t) if self.leadership else []
        for event in self.events:
            if event["kind"] == "formation":  # a new leader's plan, as it announced it
                self.formation = SlotPlan(
                    np.array(event["from"]), np.array(event["to"]), event["start"], event["duration"]
                )
        if world.t + 1e-9 >= self._next_drop_check:  # what was dropped, as events, once a second at most
            self._next_drop_check += DROP_EVENTS_S
            self.events += self.drop_events(world.t)
        alive = self.leadership.alive if self.leadership else self._everyone
        lead = self.current_leader
        # The robots a policy drives; a crashed one stays put.
        driven = None if drive is None else np.asarray(drive[2], dtype=bool) & alive
        cmd_v, cmd_w = np.zeros(self.n), np.zeros(self.n)
        if self.leadership is None:  # each brain's odometry, for its estimator
            pose, body = self.odometry.poses(), self.odometry.body_velocity()
            for robot, agent in self.agents.items():
                agent.on_odometry(world.t, pose[robot], body[robot])
            if self._own is not None:
                self._own.on_odometry(world.t, pose[self._hosted_rows], body[self._hosted_rows, 0])
        t_move = world.t - self.scenario.leader.warmup
        if lead is not None and t_move >= 0 and not self.motion.done:
            # Where the leader's brain says its slot is (a front handover moves it).
            slot = self.agents[lead].lead_slot(world.t) if self.leadership else (0.0, 0.0)
            cmd_v[lead], cmd_w[lead] = self.motion.command(t_move, world.pose[lead], slot, lead)
        self._track(cmd_v, cmd_w, alive, lead, driven, moving=t_move >= 0)
        if driven is not None:
            np.copyto(cmd_v, drive[0], where=driven)
            np.copyto(cmd_w, drive[1], where=driven)
        self.commands = (cmd_v, cmd_w)
        world.step(cmd_v, cmd_w)
        self.odometry.step()
        readings = None if self.sensors is None else self.sensors.read(world.t, world.pose)
        if readings is not None:
            self._sense(readings, alive)
        samples = self.imu.update(world.t, world.velocity[:, :2], world.pose[:, 2], world.velocity[:, 2])
        self.samples = samples
        if samples is not None:
            # Hosted followers never lead: their samples go nowhere (the log still has them).
            for k in np.flatnonzero(self._has_brain[samples.robot] & alive[samples.robot]):
                robot = int(samples.robot[k])
                self.agents[robot].on_imu(float(samples.t[k]), samples.accel[k], float(samples.gyro[k]))
                if robot == lead:
                    odometry = self.odometry.poses() if self.odometry.model is not None else None
                    estimate = self.agents[robot].estimator.position
                    t = float(samples.t[k])
                    slots = self.formation.offsets(t)
                    self.trace.record(t, world.pose, estimate, robot, slots, alive, odometry)
            if self._own is not None:
                self._hosted_imu(samples, alive)
        self.message = None
        # Only a leader's brain publishes, and with leadership on a leader decides every cycle: the
        # robots that did not decide this one (hosted followers between heartbeats) need not be asked.
        speakers = self.agents.values()
        if self.leadership is not None:
            speakers = [self.agents[robot] for robot in np.flatnonzero(self._deciding).tolist()]
        for agent in speakers:
            if alive[agent.robot]:
                message = agent.publish()
                if agent.robot == lead:
                    self.message = message
        self.network.settle()

    def _hosted_imu(self, samples: ImuSamples, alive: NDArray[np.bool_]) -> None:
        """The hosted followers' IMU samples, into their own poses' bank (those at one moment at once)."""
        robots = samples.robot
        hosted = np.flatnonzero(~self._has_brain[robots] & alive[robots])
        times = samples.t[hosted]
        # In time order, as np.unique gives them; a set of Python floats costs a tenth of it (one
        # time an update, as the IMUs sample).
        for t in sorted(set(times.tolist())):
            k = hosted[times == t]
            self._own.on_imu(t, self._row_of[robots[k]], samples.accel[k], samples.gyro[k])

    def _leadership(self, t: float) -> list[dict]:
        """The world's events, then every robot's own decision (:meth:`RobotAgent.decide`), as events.

        Each robot reads its own battery gauge and its odometry
        (:class:`swarm.sim.odometry.OdometryReadout`). Robots the run hosts
        decide only in the cycles they have work in (:meth:`agents.hosting.FlockHost.due`:
        frames, a timer, presence, an order), in id order as all of them would;
        a follower hearing its leader's heartbeats does not decide at all: its host
        takes them for it (:class:`agents.election.ElectionHost`), and it renews its
        lease from them when it next has something to decide.
        """
        leadership = self.leadership
        events = leadership.world_events(t)
        pose, body = self.odometry.poses(), self.odometry.body_velocity()
        up = leadership.alive & self._has_brain
        deciding = up
        if self.host is not None and self.host.elections is not None:  # then only when there is work
            deciding = up & self.host.due(t, self.n, leadership.battery)
            self._read_odometry(t, up & ~deciding, pose, body)
        self._deciding = deciding
        robot_events = []
        for robot in np.flatnonzero(deciding).tolist():
            decided = self.agents[robot].decide(t, leadership.charge(robot), pose[robot], body[robot])
            robot_events += [event.as_dict() for event in decided]
        return events + robot_events + leadership.record(t, robot_events)

    def _read_odometry(
        self, t: float, idle: NDArray[np.bool_], pose: NDArray[np.float64], body: NDArray[np.float64]
    ) -> None:
        """The robots ``idle`` this cycle (nothing to decide) still take the odometry their brains keep.

        :meth:`RobotAgent.decide` hands a brain its odometry first thing; a
        brain that does not decide keeps the reading of its last IMU sample
        (where it would open a stream from, should it lead) and, if it reads
        every cycle (:attr:`RobotAgent.reads_odometry_every_cycle`), every one.
        """
        if not self._odometry_every_cycle:
            sampled = np.zeros(self.n, dtype=bool)
            if self.samples is not None:
                sampled[self.samples.robot] = True
            idle = idle & sampled
        for robot in np.flatnonzero(idle).tolist():
            self.agents[robot].on_odometry(t, pose[robot], body[robot])

    def _sense(self, r: RangeBearingReadings, alive: NDArray[np.bool_]) -> None:
        """Every robot's range-and-bearing readings ``r``, each robot's handed to its own brain.

        A hosted follower's brain hands its readings on to the flock it is a row of; once every
        robot has had its own, each flock takes all of them in one pass (the host's flushes, the
        hosted flock's): the same as taking them robot by robot, since each row's correction is
        its own."""
        world = self.world
        self.readings = r
        bounds = np.searchsorted(r.observer, np.arange(self.n + 1))
        tau = self.scenario.follower.correction_tau
        poses = None if self.flock is None else self.own_poses()  # the hosted followers' own, once
        for observer in np.flatnonzero((bounds[1:] > bounds[:-1]) & alive).tolist():
            lo, hi = bounds[observer], bounds[observer + 1]
            targets, distances, bearings = r.target[lo:hi], r.range[lo:hi], r.bearing[lo:hi]
            if observer in self.agents:
                self.agents[observer].on_range_bearing(world.t, targets, distances, bearings)
            elif self.flock is not None:  # a hosted follower of the one leader (leadership off)
                # its brain's part, as RobotAgent.on_range_bearing, from where it thinks it is (own_poses)
                seen = Sightings(
                    world.t, poses[observer], self.lead, self.offsets, targets, distances, bearings, tau
                )
                self.flock.queue_readings(int(self._row_of[observer]), seen)
        if self.host is not None:
            self.host.flush()
        if self.flock is not None:
            self.flock.flush()

    def _track(
        self,
        cmd_v: NDArray[np.float64],
        cmd_w: NDArray[np.float64],
        alive: NDArray[np.bool_],
        lead: int | None,
        driven: NDArray[np.bool_] | None,
        moving: bool,
    ) -> None:
        """Every follower reads the bus; the pursuit commands those that track a slot, in place.

        The hosted flock's robots in one call on their rows, from their own poses
        (:meth:`agents.flock.FollowerFlock.commands`), once their bank has calibrated; every
        other follower (a brain's, a seat of the host's flocks) in one call on the rows of all
        the robots. A robot with no slot yet stands still, and so does everyone during the
        warm-up (``moving`` false: the IMUs calibrate at rest). A robot the policy drives
        (``driven``) still receives; its command is the policy's (:meth:`step` replaces it).
        """
        if self.host is not None:  # every follower is a seat of its flocks: asked flock by flock
            followers, seated = [], self._tracking_seats(alive, lead)
        else:
            followers = [
                (agent.robot, follower)
                for agent in self.agents.values()
                if alive[agent.robot] and agent.robot != lead and (follower := agent.tracking()) is not None
            ]
            seated = []
        flock = self.flock
        if flock is not None:
            flock.receive()
        if not moving:
            return
        if flock is not None and flock.slots and (self._own is None or not self._own.calibrating):
            rows = self._hosted_rows
            cmd_v[rows], cmd_w[rows] = flock.commands(self._hosted_poses(self.odometry.poses()))
        if not followers and not seated:
            return
        tracks = np.zeros(self.n, dtype=bool)
        if followers:
            tracks[[robot for robot, _ in followers]] = True
        for _, robots, _ in seated:
            tracks[robots] = True
        if driven is not None:
            tracks &= ~driven
        if not np.count_nonzero(tracks):  # not .any(): a third of its cost on small arrays
            return
        slot, slot_velocity = np.zeros((self.n, 2)), np.zeros((self.n, 2))
        seats: dict[int, tuple[FollowerFlock, list[int], list[int]]] = {}
        for robot, follower in followers:
            if follower.flock is follower:  # a brain of its own, a flock of one
                slot[robot], slot_velocity[robot] = follower.slot[0], follower.slot_velocity[0]
                continue
            # A hosted seat, a row of a shared flock: each flock's rows are gathered at once below.
            _, robots, rows = seats.setdefault(id(follower.flock), (follower.flock, [], []))
            robots.append(robot)
            rows.append(follower.row)
        for flock_of, robots, rows in [*seats.values(), *seated]:
            slot[robots], slot_velocity[robots] = flock_of.slot[rows], flock_of.slot_velocity[rows]
        v, w = pursuit_commands(self._own_poses(tracks), slot, slot_velocity, self._gains)
        np.copyto(cmd_v, v, where=tracks)
        np.copyto(cmd_w, w, where=tracks)

    def _tracking_seats(
        self, alive: NDArray[np.bool_], lead: int | None
    ) -> list[tuple[FollowerFlock, NDArray[np.intp], NDArray[np.intp]]]:
        """The robots in seats of the host's flocks that track a slot now, as ``(flock, robots, rows)``.

        What :meth:`RobotAgent.tracking` says robot by robot, flock by flock: a robot has a
        seat only while it follows (not while it leads, nor once it is down), every flock with
        one is drained (once a cycle), and a seated robot tracks once its flock has a slot and
        its own IMU has calibrated (which, once done, stays done until it reboots).
        """
        tracking = []
        for flock, robots, rows in self.host.seated():
            keep = alive[robots] & (robots != (-1 if lead is None else lead))
            if not keep.any():
                continue
            robots, rows = robots[keep], rows[keep]
            self.host.drain(flock)
            if not flock.slots:
                continue
            for robot in robots[~self._calibrated[robots]].tolist():
                self._calibrated[robot] = not self.agents[robot].estimator.calibrating
            ready = self._calibrated[robots]
            tracking.append((flock, robots[ready], rows[ready]))
        return tracking

    def own_poses(self) -> NDArray[np.float64]:
        """``(n, 3)`` where each robot's brain thinks it is (:attr:`agents.robot.RobotAgent.pose`):
        its odometry, or with the ``odometry`` estimator that fused with its gyro.

        What a follower tracks its slot from, and so what an observation of "what the robot
        knows of itself" should show (the odometry alone is what it reads, not what it uses).
        """
        return self._own_poses(self._everyone)

    def _own_poses(self, asked: NDArray[np.bool_]) -> NDArray[np.float64]:
        """:meth:`own_poses`, asking the robots' own brains only for the rows ``asked`` (the others are
        their odometry's): a brain's estimate costs microseconds, and the pursuit needs only the
        trackers' (a leader's is not one). The hosted robots' bank gives all its rows at once, and
        so does the host's for its brains (:meth:`agents.hosting.FlockHost.own_poses`: what each
        one's :attr:`agents.robot.RobotAgent.pose` is)."""
        odometry = self.odometry.poses()
        if self.scenario.estimator.mode != "odometry":
            return odometry
        poses = odometry.copy()
        if self.host is not None:  # every brain is the host's
            robots = np.flatnonzero(asked)
            have, own = self.host.own_poses(robots)
            poses[robots[have]] = own
        else:
            for robot, agent in self.agents.items():
                own = agent.pose if asked[robot] else None
                if own is not None:
                    poses[robot] = own
        if self._own is not None:
            poses[self._hosted_rows] = self._hosted_poses(odometry)
        return poses

    def _hosted_poses(self, odometry: NDArray[np.float64]) -> NDArray[np.float64]:
        """The hosted robots' rows of :meth:`own_poses`: their filter bank's (those that fuse their
        odometry with their gyro), else (no bank, or none before their first odometry) their rows of
        ``odometry``, every robot's."""
        own = None if self._own is None else self._own.poses()
        return odometry[self._hosted_rows] if own is None else own

    def metrics(self, status: str) -> dict:
        """Every error of the run so far, as written to ``metrics.json``."""
        trace = self.trace
        t, poses, estimate = trace.arrays()
        if self.leadership is not None:
            report = base_report(self.scenario, status, self.world)
            if len(t):
                report["leadership"] = leadership_metrics(
                    t,
                    poses,
                    trace.leaders,
                    trace.offsets,
                    trace.alive,
                    self.leadership.handovers.records,
                    self.scenario.leadership.transient_s,
                    self.scenario.leadership.recovery_margin,
                    self.configs[0].period,
                    self.scenario.leadership.rejoin_m,
                )
        else:
            report = run_metrics(
                self.scenario, status, self.lead, self.offsets, t, poses, estimate, self.followers, self.world
            )
        if trace.odometry is not None and len(t):
            report["odometry"] = odometry_report(poses, trace.odometry, self.scenario.odometry.preset)
        report["dropped"] = dropped_report(*self.dropped())
        return report

    def drop_events(self, t: float) -> list[dict]:
        """A ``dropped`` event for each robot (``robot: null``: the shared connections) that dropped
        anything since the last call, with the counts by reason since then."""
        robots, shared = self.dropped()
        now = {**robots, None: shared}
        events = []
        term = self.leadership.term if self.leadership is not None else 0
        for robot, counts in now.items():
            if not counts:  # nothing dropped yet (most robots), so nothing new: no subtraction to pay
                continue
            new = counts - self._reported_drops.get(robot, Counter())
            if new:
                events.append({"t": t, "kind": "dropped", "term": term, "robot": robot, "reasons": dict(new)})
        self._reported_drops = now
        return events

    def close(self) -> None:
        """Close every robot's bus and the network (Zenoh sessions are real sockets and threads)."""
        self.network.close()

    def write_metrics(self, status: str) -> dict:
        """Write ``metrics.json`` and return it.

        The file is strict JSON: a NaN or ±inf (an error with no samples to measure) is written as
        ``null``, since ``NaN`` is not JSON and ``JSON.parse`` refuses it. The returned dict keeps them.
        """
        from swarm.log.runlog import strict_json

        data = self.metrics(status)
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "metrics.json").write_text(strict_json(data, indent=2))
        return data


class StopRequest:
    """Ctrl-C and SIGTERM, taken between two ticks: a signal only asks the loop to stop.

    A ``KeyboardInterrupt`` raised wherever the signal lands can cut a log
    record in half (the MCAP writer mid-chunk), and then the metrics written
    after it cannot be read back (seen once in CI). Between :meth:`install`
    and :meth:`restore` both signals set :attr:`requested` instead, and the
    loop stops at the next tick; a second signal interrupts at once. Off the
    main thread (no signal handlers there) it does nothing.
    """

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, object] = {}

    def install(self) -> None:
        """Take SIGINT and SIGTERM until :meth:`restore`."""
        if threading.current_thread() is not threading.main_thread():
            return
        for signum in (signal.SIGINT, signal.SIGTERM):
            self._previous[signum] = signal.signal(signum, self._ask)

    def _ask(self, signum: int, frame: object) -> None:
        if self.requested:  # asked twice: a step that does not end must not hold the process
            raise KeyboardInterrupt
        self.requested = True

    def restore(self) -> None:
        """Give the signals back to whoever had them."""
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()


REFERENCE_EVERY_S = 5.0
"""How often the followers' references go into the log (Foxglove draws the latest)."""

PROGRESS_EVERY_S = 0.1
"""Simulated seconds between two updates of the progress bar: a bar call a tick would cost more than
some of the tick's own work, and a tenth of a second is finer than any bar can show."""


class Recorder:
    """What ``swarm run`` does with every tick: step the run, and record what happened.

    Every event goes to ``events.jsonl``; with a log (``swarm.log.runlog.RunLog``)
    the tick's roles, poses, commands, formation error, IMU samples, symbols,
    collisions and now and then the followers' references go into it too.
    :func:`execute` runs it tick by tick, and so does ``swarm bench sim``,
    which is how the bench times the very path a run takes.

    Args:
        run: the run to step.
        events: the open ``events.jsonl`` (the caller closes it).
        log: the run's log, or ``None`` (``output.log`` off and no live view).
        live: the live view pacing the run, if any.
    """

    def __init__(self, run: Run, events: TextIO, log: RunLog | None = None, live: LiveView | None = None):
        sc = run.scenario
        self.run, self.events, self.log, self.live = run, events, log, live
        self.pose_every = max(1, round(1.0 / (sc.output.pose_rate_hz * sc.world.dt)))
        self.reference_every = max(1, round(REFERENCE_EVERY_S / sc.world.dt))
        self.radius = np.array([r["radius"] for r in scene_of(sc)[1]])
        self.roles: tuple | None = None  # (leader, alive) as /roles last drew them

    def record(self, event: dict) -> None:
        """One event, into ``events.jsonl`` and the log."""
        self.events.write(json.dumps(event) + "\n")
        if self.log:
            details = {k: v for k, v in event.items() if k not in ("t", "kind", "robot")}
            self.log.event(event["t"], event["kind"], event["robot"], **details)

    def tick(self, i: int) -> None:
        """Tick ``i`` (from 0): one :meth:`Run.step`, then what it did, recorded."""
        run, log = self.run, self.log
        world = run.world
        run.step()
        for event in run.events:
            self.record(event)
        if run.events:
            self.events.flush()
        collisions = world.drain_collisions()
        if log is None:
            return
        t = world.t
        if self.live is not None:
            self.live.pace(t)
        alive = run.leadership.alive if run.leadership is not None else None
        now = (run.current_leader, None if alive is None else alive.tobytes())
        if now != self.roles:
            self.roles = now
            log.roles(t, now[0], np.ones(run.n, dtype=bool) if alive is None else alive, self.radius)
        if (i + 1) % self.pose_every == 0:
            log.poses(t, world.pose, world.velocity)
            log.commands(t, *run.commands)
            if run.leadership is not None and (lead := run.current_leader) is not None:
                now = world.pose[None], np.array([lead]), run.offsets[None], run.leadership.alive[None]
                log.formation(t, formation_errors(*now)[0])
        s = run.samples
        if s is not None:
            log.imu(t, s.robot, s.t, s.accel, s.gyro, s.true_accel, s.true_gyro)
        m = run.message
        if m is not None:
            log.symbols(
                t,
                m.leader,
                m.term,
                m.seq,
                m.symbols.direction.tolist(),
                m.symbols.level.tolist(),
                m.symbols.magnitude.tolist(),
            )
        for tc, a, b, kind in collisions:
            term = run.leadership.term if run.leadership else 0
            self.record({"t": tc, "kind": "collision", "term": term, "robot": a, "other": b, "against": kind})
        if (i + 1) % self.reference_every == 0:
            for follower in run.current_followers():
                log.reference(t, follower.robot, np.array(follower.reference).reshape(-1, 2))


def execute(
    run: Run, progress: bool = True, gif: bool | None = None, live: LiveView | None = None, mp4: bool = False
) -> dict:
    """Run to the end (or Ctrl-C), writing metrics, plots and the log into ``run.out``.

    ``gif`` writes ``run.gif`` (``None``: as the scenario's ``output.gif`` says),
    ``mp4`` the same animation as ``run.mp4`` (needs the ``video`` extra).

    With ``live`` (a :class:`swarm.log.live.LiveView`) every log message goes to
    its viewers as well (even with ``output.log`` off), and the run keeps to the
    view's pace while someone watches.

    Returns:
        The metrics document. A Ctrl-C stops the loop, writes everything for the
        part that ran (``status: interrupted``) and re-raises.
    """
    from tqdm import tqdm

    from swarm.log.runlog import RunLog

    sc = run.scenario
    run.out.mkdir(parents=True, exist_ok=True)
    obstacles, robots = scene_of(sc)
    log_path = run.out / "run.mcap" if sc.output.log else None
    log = RunLog(log_path, live=live) if log_path is not None or live is not None else None
    world = run.world
    steps = round(sc.duration / sc.world.dt)
    status = "complete"
    events_file = open(run.out / "events.jsonl", "w")  # noqa: SIM115 (closed in the finally below)
    recorder = Recorder(run, events_file, log, live)
    if log:
        log.scene(0.0, sc.world.arena, obstacles, robots)
        log.poses(0.0, world.pose, world.velocity)
    recorder.record({"t": 0.0, "kind": "leader", "term": 0, "robot": run.lead, "reason": "scenario"})
    every = max(1, round(PROGRESS_EVERY_S / sc.world.dt))
    bar = tqdm(total=steps, desc=sc.name, unit="step", disable=not progress, mininterval=0.5)
    stop = StopRequest()
    try:
        stop.install()
        for i in range(steps):
            if stop.requested:
                raise KeyboardInterrupt
            recorder.tick(i)
            if (i + 1) % every == 0 or i + 1 == steps:
                bar.update(i + 1 - bar.n)
    except KeyboardInterrupt:
        status = "interrupted"
    finally:
        bar.close()
        stop.restore()
        for event in run.drop_events(world.t):  # what was dropped since the last look
            recorder.record(event)
        events_file.close()
        metrics = run.write_metrics(status)
        run.close()
        references = {f.robot: np.array(f.reference).reshape(-1, 2) for f in run.current_followers()}
        if log:
            for robot, points in references.items():
                log.reference(world.t, robot, points)
            log.metrics(world.t, metrics)
            log.close()
    t, poses, _ = run.trace.arrays()
    if sc.output.plot and len(t):
        from swarm.plots.figures import plot_run  # matplotlib: 1.5 s to import, only for a figure

        leaders = run.trace.leaders if run.leadership else None
        plot_run(
            run.out / "trajectory.png",
            f"{sc.name}: {sc.description}",
            sc.world.arena,
            obstacles,
            robots,
            poses,
            run.lead,
            references,
            leaders=leaders,
            handovers=metrics["leadership"]["handovers"]
            if run.leadership and "leadership" in metrics
            else None,
        )
    animations = [".gif"] * (sc.output.gif if gif is None else gif) + [".mp4"] * mp4 if len(t) else []
    for suffix in animations:
        from swarm.plots.figures import animate_run

        trace = run.trace
        animate_run(
            run.out / f"run{suffix}",
            sc.world.arena,
            obstacles,
            robots,
            t,
            poses,
            trace.leaders,
            trace.alive,
            progress=progress,
        )
    if status == "interrupted":
        raise KeyboardInterrupt
    return metrics
