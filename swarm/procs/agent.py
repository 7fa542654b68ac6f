"""``swarm agent``: one robot's brain in a process of its own, talking to ``swarm world`` over Zenoh.

The brain is the very :class:`agents.robot.RobotAgent` a ``swarm run`` steps in
process, built from the same :func:`swarm.scenario.configs.agent_configs`; only its
inputs and outputs travel: its sensor frames come from the world, its wheel
commands go back as DRIVE frames (:mod:`swarm.procs.protocol`), and what a leader
broadcasts (symbols, keyframes) goes straight to the other agents. It has its
own Zenoh session, a client of the world's hub (or of a router), announces
its presence, and is paced by the sensor frames: for each batch that arrived
it feeds the IMU samples to the brain, then answers the latest pose with a
command. It is not in lockstep with anyone: real time.

With ``[leadership] enabled`` the brain decides its own role, exactly as in
``swarm run`` (:meth:`agents.robot.RobotAgent.decide`, :mod:`agents.role`): its
elector on its own connection, its presence watch, its battery gauge (from
the SENSOR frame), and the handover triggers. Its DRIVE frames say whether it
leads, its term, and why it last handed the lead on, so that the world can
record every handover with its reason. A SENSOR frame that says the robot is
powered off (the world crashed it) shuts the brain down, closing its
connection (so its presence goes); the next powered frame reboots it with what
it kept on stable storage (its term and vote).

Before its brain boots it learns the run's id from the world by the handshake
:mod:`swarm.procs.protocol` describes (holding its robot still meanwhile), so
that every frame it sends carries the live run's id and every frame of
another run (a capture) is dropped. Its elector's roster is the scenario's
robots: a presence token for any other id is ignored and counted, and
presence alone never makes a robot a member (:mod:`agents.election`). What it
dropped, by reason, is in its last line.

It exits on the world's end-of-run marker (status 0), or when the world's
presence goes, after ``silence`` seconds without a sensor frame, or when no
world appears within ``wait`` seconds (status 1); Ctrl-C or SIGTERM: 130.
Before the first frame it waits as long as the world is there (the world
may be waiting for other agents).
"""

from __future__ import annotations

import math
import secrets
import time
from collections import Counter
from dataclasses import dataclass, replace

import numpy as np
import zenoh

from agents.flock import load_kernels as load_sighting_kernels
from agents.odometry_fusion import load_kernels
from agents.pursuit import load_kernels as load_pursuit_kernels
from agents.reassign import load_solver
from agents.reconstruct import load_kernels as load_stream_kernels
from agents.robot import RobotAgent
from comms import keys
from comms.bus import Bus
from comms.faults import FaultSpec, FaultStats, FaultyBus, robot_from_key
from comms.wire import Frame, Inbox, RunKey, WireError, decode, encode
from comms.zenoh_bus import ZenohConfig, ZenohNetwork
from swarm.procs.protocol import (
    DEFAULT_ENDPOINT,
    Drive,
    Sensor,
    drive_frame,
    drive_seq,
    read_sensor,
)
from swarm.run.runner import warn_open
from swarm.scenario.configs import agent_configs
from swarm.scenario.spec import Scenario, robot_limits
from swarm.sim.kinematics import Fleet
from swarm.sim.plant import start_poses

POLL_S = 0.0005
"""Seconds between two looks at an empty sensor subscription (a tick is 10 ms)."""


@dataclass(frozen=True)
class AgentOptions:
    """How the agent reaches the world.

    Args:
        connect: the world's hub, or a Zenoh router the world is connected to.
        wait: seconds to keep trying to reach it, and for the world's presence to show.
        silence: seconds without a sensor frame, once they flowed, after which the world is gone.
    """

    connect: str = DEFAULT_ENDPOINT
    wait: float = 30.0
    silence: float = 5.0

    def __post_init__(self) -> None:
        if not (self.wait >= 0 and self.silence > 0):
            raise ValueError("wait must be >= 0 and silence positive")


class AgentProcess:
    """Robot ``robot``'s brain, about to meet the world; :meth:`execute` runs it until the world ends."""

    def __init__(self, scenario: Scenario, robot: int, options: AgentOptions | None = None) -> None:
        n = scenario.robot_count
        if not 0 <= robot < n:
            raise ValueError(f"--robot {robot} is not one of the {n} robots of {scenario.name}")
        self.scenario = sc = scenario
        self.robot = robot
        self.options = options or AgentOptions()
        fleet = Fleet([robot_limits(r) for r in sc.expanded_robots()])
        poses0, offsets = start_poses(sc)
        self.config = agent_configs(sc, fleet, poses0, offsets)[robot]
        # Before the world's clock starts: on a fresh install compiling takes seconds.
        if self.config.estimator.mode == "odometry":
            load_kernels()
        load_pursuit_kernels()  # every robot may follow, with leadership mid-run
        load_stream_kernels()  # every robot's brain encodes or rebuilds a stream from its first sample
        if self.config.correction_tau is not None:
            load_sighting_kernels()  # and then close its loop on what it sees
        if self.config.front_handover:
            load_solver()  # a new leader plans where everyone goes
        self.secret = sc.comms.key.encode() or None
        self.epoch = secrets.randbits(32)  # this agent's stream: the world echoes it (the handshake)
        self.key: RunKey | None = None  # the run's, once the handshake has told which run is live
        self.inbox: Inbox | None = None
        self.roster = frozenset(range(n))
        self.agent: RobotAgent | None = None
        self.saved: tuple[int, int | None] = (0, None)  # its stable storage: term and vote
        self.handed: tuple[str, int] = ("", 0)  # why it last handed the lead on, and in which term
        self.booted = False
        self.frames = 0
        self.drives = 0
        self.sightings = 0  # range-and-bearing readings handed to its brain
        self._seq = 0
        self._dropped: Counter[str] = Counter()  # before the run is known, and earlier boots' brains
        self.now = 0.0  # the simulated time of the latest sensor frame: the faults' clock
        self.faults = FaultStats()  # what the scenario's comms.faults did to earlier boots' messages

    def _say(self, text: str) -> None:
        print(f"robot {self.robot}: {text}", flush=True)

    def _connect(self) -> None:
        """Open the session, retrying until the world is up or ``wait`` runs out."""
        deadline = time.monotonic() + self.options.wait
        while True:
            try:
                self.network = ZenohNetwork(ZenohConfig(router=self.options.connect), lockstep=False)
                self.bus = self.network.connect()
                return
            except zenoh.ZError as exc:
                if time.monotonic() > deadline:
                    raise OSError(f"cannot reach the world at {self.options.connect}: {exc}") from None
                time.sleep(0.1)

    def _start(self, first: Sensor) -> None:
        """Boot the brain at ``first`` (its own connection); it calibrates standing still from then.

        A first boot after the swarm got under way joins where the robot is;
        a reboot (after the world powered it off) keeps its stable storage.
        """
        sc, c = self.scenario, self.config
        t0 = max(0.0, first.t - sc.world.dt)
        reboot = self.booted
        late = reboot or t0 >= sc.leader.warmup
        rng = np.random.Generator(np.random.PCG64([sc.seed, self.robot, int(reboot)]))
        # A process that joins late with no stable storage may be a restart that already voted in
        # a term, so it must not vote for a while (see Elector); a reboot kept its term and vote.
        quiet = 2.0 * sc.leadership.election.election_timeout[1] if late and not reboot else 0.0
        self.agent = agent = RobotAgent(
            c, self._brains_bus(), t0=t0, rejoin=late, rng=rng, saved=self.saved, quiet=quiet
        )
        self.booted = True
        self._link_token.close()
        if late and not sc.leadership.enabled:
            agent.decide(first.t, first.battery, first.pose, first.velocity[:2])  # its odometry
            if c.robot == c.leader:
                agent.lead(0)
            else:
                agent.follow(c.leader, 0, await_keyframe=True)
        self._say(f"started at t={first.t:.2f} s as {'leader' if agent.is_leader else 'follower'}")

    def _brains_bus(self) -> Bus:
        """The brain's own connection, behind the scenario's ``comms.faults`` as in ``swarm run``: on
        what it receives, on the simulated clock, seeded as there (the link to the world is not
        faulted: in process a robot's sensors are no messages)."""
        bus = self.network.connect()
        faults = self.scenario.comms.faults
        if faults == FaultSpec.none():
            return bus
        return FaultyBus(bus, self.robot, faults, self.scenario.seed, lambda: self.now, robot_from_key)

    def _shut_down(self, t: float) -> None:
        """The world powered the robot off: its brain and its connection go; its storage stays."""
        self.saved = self.agent.stable_storage
        self._dropped += self.agent.dropped_by_reason()
        self.faults += self._fault_stats()
        self.agent.close()
        self.agent = None
        self._say(f"powered off at t={t:.2f} s")

    def _answer(self, batch: list[Sensor]) -> None:
        """Feed a batch of sensor frames to the brain, and answer the latest with a DRIVE."""
        latest = batch[-1]
        self.now = latest.t
        if not latest.powered:
            if self.agent is not None:
                self._shut_down(latest.t)
            self._drive(Drive(latest.t, calibrating=True, term=self.saved[0]), self.key)
            return
        if self.agent is None:
            self._start(batch[0])
        agent = self.agent
        for sensor in batch:
            if sensor.imu is not None:
                t, ax, ay, gyro = sensor.imu
                agent.on_imu(t, (ax, ay), gyro)
        was = (agent.is_leader, agent.following)
        for event in agent.decide(latest.t, latest.battery, latest.pose, latest.velocity[:2]):
            if event.kind == "transfer":
                self.handed = (str(event.details.get("reason", "")), event.term)
        if (agent.is_leader, agent.following) != was and (agent.is_leader or agent.following is not None):
            role = "leads" if agent.is_leader else f"follows robot {agent.following}"
            self._say(f"{role} in term {agent.term} from t={latest.t:.2f} s")
        seen = [sensor for sensor in batch if sensor.readings is not None]
        if seen:  # its range-and-bearing sensor's latest cycle, read where it now thinks it is
            readings = np.array(seen[-1].readings, dtype=np.float64).reshape(-1, 3)
            agent.on_range_bearing(
                seen[-1].t, readings[:, 0].astype(np.int64), readings[:, 1], readings[:, 2]
            )
            self.sightings += len(readings)
        command = agent.command()
        agent.publish()  # a leader's symbols, straight to the followers
        v, omega = command if command is not None else (0.0, 0.0)
        reason, term = self.handed
        handed = reason if agent.term <= term + 1 else ""  # until its successor's term has begun
        drive = Drive(latest.t, v, omega, command is None, agent.estimator.calibrating, agent.term, handed)
        self._drive(drive, self.key)

    def _drive(self, drive: Drive, key: RunKey) -> None:
        self._seq = drive_seq(self._seq, drive.t)
        frame = drive_frame(self.robot, self._seq, drive, self.epoch)
        self.bus.publish(keys.drive(self.scenario.swarm, self.robot), encode(frame, key))
        self.drives += 1

    def _handshake(self, batch: list[tuple[str, bytes]]) -> list[tuple[str, bytes]]:
        """Before the run is known: hold still in each run heard, until the world echoes our epoch.

        Returns what is left of the batch once a SENSOR frame echoing this
        agent's epoch confirmed its run (that frame first), or ``[]``.
        """
        latest: dict[int, tuple[Frame, Sensor]] = {}
        for k, (key, payload) in enumerate(batch):
            try:
                frame = decode(payload, self.secret)
            except WireError as exc:
                self._dropped[exc.reason] += 1
                continue
            if frame.sender != keys.sender(key):
                self._dropped["wrong_sender"] += 1
                continue
            try:
                sensor = read_sensor(frame)
            except ValueError:
                self._dropped["bad_payload"] += 1
                continue
            if sensor.echo == self.epoch:  # only the live world can have heard our epoch
                self.key = RunKey(self.secret or b"", frame.run)
                self.inbox = Inbox(self.key, keys.sender)
                self.config = replace(self.config, key=self.key)
                self._say(f"in run {frame.run:#018x}")
                return batch[k:]
            latest[frame.run] = (frame, sensor)
        for run, (_, sensor) in list(latest.items())[-4:]:  # a few runs at most: captures are cheap
            self._drive(Drive(sensor.t, calibrating=True), RunKey(self.secret or b"", run))
        return []

    def _fault_stats(self) -> FaultStats:
        """What the faults did to the running brain's messages (none without faults or a brain)."""
        bus = None if self.agent is None else self.agent.bus
        return bus.stats if isinstance(bus, FaultyBus) else FaultStats()

    def dropped(self) -> Counter[str]:
        """What this agent dropped, by reason: its handshake's, its inbox's, its brain's and elector's."""
        counts = Counter(self._dropped)
        if self.inbox is not None:
            counts += self.inbox.dropped
        if self.agent is not None:
            counts += self.agent.dropped_by_reason()
        return counts

    def execute(self) -> int:
        """Run until the world ends the run (0), disappears (1) or Ctrl-C (130)."""
        if not self.secret:
            warn_open("swarm agent")
        try:
            self._connect()
        except KeyboardInterrupt:
            return 130
        try:
            why, code = self._loop(), 0
        except _LoopEndError as gone:
            why, code = str(gone), gone.code
        except KeyboardInterrupt:
            why, code = "interrupted", 130
        finally:
            self.network.close()
        dropped = ", ".join(f"{reason} {count}" for reason, count in sorted(self.dropped().items())) or "none"
        seen = ""
        if self.sightings:
            follower = None if self.agent is None else self.agent.follower
            shift = (
                "" if follower is None else " (slot moved {:+.3f}, {:+.3f} m)".format(*follower.correction[0])
            )
            seen = f", {self.sightings} range-and-bearing readings{shift}"
        faults = self.faults + self._fault_stats()
        hurt = ""
        if self.scenario.comms.faults != FaultSpec.none():
            hurt = (
                f"; faults: {faults.dropped_loss} lost, {faults.dropped_partition} cut off by a partition,"
                f" {faults.delayed} delayed, {faults.duplicated} duplicated, {faults.reordered} reordered"
            )
        self._say(
            f"{why}: {self.frames} sensor frames, {self.drives} drives sent{seen}; dropped: {dropped}{hurt}"
        )
        return code

    def _loop(self) -> str:
        """Answer sensor frames until the end-of-run marker; :class:`_LoopEndError` if the world goes."""
        sc, options = self.scenario, self.options
        sensors = self.bus.subscribe(keys.sensor(sc.swarm, self.robot))
        world = self.bus.watch(keys.world(sc.swarm))
        # Announced after subscribing: the world may start the clock as soon as it sees us. Once the
        # brain is up its own token stands for the robot (and goes when the world powers it off).
        self._link_token = self.bus.announce(keys.presence(sc.swarm, self.robot))
        self._say(f"connected to {options.connect}")
        seen_world, start, last = False, time.monotonic(), math.inf
        while True:
            for _, alive in world.drain():
                seen_world |= alive
                if not alive:
                    raise _LoopEndError("the world left")
            batch = []
            arrived = [(message.key, message.payload) for message in sensors.drain()]
            if self.inbox is None and arrived:
                arrived = self._handshake(arrived)
            for key, payload in arrived:
                frame = self.inbox.accept(payload, key)
                if frame is None:
                    continue
                try:
                    sensor = read_sensor(frame)
                except ValueError:
                    self.inbox.dropped["bad_payload"] += 1
                    continue
                if sensor.end:
                    if batch:
                        self._answer(batch)
                    return "end of run"
                batch.append(sensor)
            now = time.monotonic()
            if batch:
                self.frames += len(batch)
                self._answer(batch)
                last = now
            elif now - last > options.silence:
                raise _LoopEndError(f"no sensor frame for {options.silence} s")
            elif not seen_world and now - start > options.wait:
                raise _LoopEndError(f"no world within {options.wait} s")
            else:
                time.sleep(POLL_S)


class _LoopEndError(Exception):
    """The loop is over: ``code`` is the process's exit status."""

    def __init__(self, why: str, code: int = 1) -> None:
        super().__init__(why)
        self.code = code
