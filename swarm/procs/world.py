"""``swarm world``: a scenario's physics in real time, its robots' brains in other processes.

The world is :class:`swarm.run.runner.Run`'s world, IMUs and motion source (built
by ``Run`` itself, on the in-process transport, whose brains are never
stepped), driven by what the agents answer over Zenoh instead of by brains
in this process. One tick, every ``dt``:

1. drain presence changes and DRIVE frames; a robot is *driven* while its
   agent is present and has answered within ``drive_timeout`` simulated
   seconds, else it is commanded to stop (its drive brakes it);
2. command every robot: the leader (the driven robot whose agent says it
   leads, the highest term if several do) from the motion source, the others
   their latest DRIVE; all at rest during the warm-up, as in ``Run.step``;
3. step the physics, sample the IMUs, publish every robot's SENSOR frame;
4. sleep until the wall clock reaches the simulated time divided by
   ``speed`` (or record how far behind it is: the world never skips, it only
   runs late).

Before the first tick it waits (``wait`` seconds at most) for every robot's
agent to announce itself, so that all calibrate together from ``t = 0``. At
the end (the duration, Ctrl-C or SIGTERM) it sends every robot the
end-of-run marker, waits briefly for the agents to leave, and writes what it
can measure: ``metrics.json``, ``events.jsonl``, ``trajectory.png`` and the
MCAP log. It cannot measure what lives in the agents (their references, the
codec error): those are the agents' own. With a :class:`swarm.log.live.LiveView`
every message of the log goes to Foxglove viewers as well, as in ``swarm run``.

It draws the run's id (``comms.wire.RunKey``): every frame of the run carries
it, frames of any other run (a capture) are dropped, and agents learn it by
the handshake :mod:`swarm.procs.protocol` describes. Everything it drops is
counted, per robot and by reason, in the ``dropped`` section of its metrics
and in ``dropped`` events: frames that fail the wire's checks or name another
sender than their key, DRIVE frames with a bad payload, frames on the keys of
robots the scenario does not have (``unknown_robot``), and presence tokens
for ids that are none of its robots (``unknown_presence``: anyone can declare
a token, so one never makes a robot).
"""

from __future__ import annotations

import json
import math
import secrets
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import zenoh
from numpy.typing import NDArray

from agents.messages import decode_symbols
from agents.reassign import SlotPlan, decode_plan
from agents.robot import order_frame
from comms import keys
from comms.wire import Inbox, Kind, RunKey, authenticated, encode
from comms.zenoh_bus import ZenohConfig, ZenohNetwork
from swarm.log.runlog import strict_json
from swarm.procs.protocol import (
    DEFAULT_ENDPOINT,
    Sensor,
    read_drive,
    sensor_frame,
)
from swarm.run.leadership import HandoverLog
from swarm.run.metrics import dropped_report, formation_errors, leadership_metrics
from swarm.run.runner import DROP_EVENTS_S, StopRequest, warn_open
from swarm.scenario.configs import scene_of
from swarm.scenario.spec import Scenario, star_codec
from swarm.sim.battery import Batteries
from swarm.sim.imu import ImuSamples
from swarm.sim.plant import Plant, odometry_readout, range_bearing_sensors, with_overrides
from swarm.sim.range_bearing import RangeBearingReadings

if TYPE_CHECKING:
    from swarm.log.live import LiveView

LEAVE_S = 3.0
"""Wall seconds the world waits at the end for the agents to leave before it closes the hub."""


@dataclass(frozen=True)
class WorldOptions:
    """How the world meets its agents.

    Args:
        listen: be the hub, listening on this endpoint.
        connect: connect to a Zenoh router here instead (``listen`` is then unused).
        wait: wall seconds to wait for every agent before the clock starts.
        drive_timeout: simulated seconds without an answer before a robot is stopped.
        status_every: simulated seconds between status lines (0: none).
        speed: simulated seconds per wall second (1: real time). The agents keep up or
            answer late: their brains run on the simulated time their frames carry.
    """

    listen: str = DEFAULT_ENDPOINT
    connect: str | None = None
    wait: float = 30.0
    drive_timeout: float = 0.5
    status_every: float = 5.0
    speed: float = 1.0

    def __post_init__(self) -> None:
        if not (self.wait >= 0 and self.drive_timeout > 0 and self.status_every >= 0):
            raise ValueError("wait and status_every must be >= 0 and drive_timeout positive")
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"speed must be a positive number, got {self.speed!r}")

    def zenoh(self) -> ZenohConfig:
        """The world's network: a hub on ``listen``, or a client of the router at ``connect``."""
        if self.connect is not None:
            return ZenohConfig(router=self.connect)
        return ZenohConfig(endpoints=(self.listen,))


class WorldProcess:
    """One scenario's world, waiting for its agents; :meth:`execute` runs it to the end."""

    def __init__(
        self,
        scenario: Scenario,
        out: Path,
        options: WorldOptions | None = None,
        seed: int | None = None,
        duration: float | None = None,
    ) -> None:
        self.options = options or WorldOptions()
        self.scenario = sc = with_overrides(scenario, seed, duration)
        self.plant = Plant(sc, np.random.Generator(np.random.PCG64(sc.seed)))
        self.out = Path(out)
        self.world = self.plant.world
        self.n = n = self.plant.n
        self.run_id = secrets.randbits(64)
        self.key = RunKey.of(sc.comms.key, self.run_id)
        self.epoch = secrets.randbits(32)  # the world's stream of SENSOR frames
        self.echo = [0] * n  # per robot, the epoch of its latest accepted DRIVE: the agents' handshake
        self.codec = star_codec(sc)
        self.present = np.zeros(n, dtype=bool)
        self.answering = np.zeros(n, dtype=bool)
        self.drive_t = np.full(n, -math.inf)
        self.drive_v, self.drive_w = np.zeros(n), np.zeros(n)
        self.leading = np.zeros(n, dtype=bool)
        self.calibrating = np.zeros(n, dtype=bool)
        self.term = np.zeros(n, dtype=np.int64)
        self.leader: int | None = None
        self.leader_term: int | None = None
        self.distance = np.zeros(n)
        self.records: list[dict] = []
        self.agents = {i: {"seen": [], "lost": [], "silent": [], "answers": 0, "lag": []} for i in range(n)}
        self.lag: list[float] = []
        self.work: list[float] = []
        self.trace_t: list[float] = []
        self.trace_poses: list[NDArray[np.float64]] = []
        self.trace_leaders: list[int] = []
        self.trace_driven: list[NDArray[np.bool_]] = []
        self.trace_slots: list[NDArray[np.float64]] = []
        # Where the leader's brain says the slots are: the mission's, or a front handover's plan as the
        # leader broadcasts it (its driver, the world's route, puts it in its slot of the plan).
        self.front = sc.formation.handover == "front"
        self.plan = SlotPlan.fixed(self.plant.offsets)
        self._plans_of: dict[int, tuple[int, SlotPlan]] = {}  # each robot's latest plan, and its term
        self.plan_inboxes = [Inbox(self.key, keys.sender) for _ in range(n)]
        # The world's side of rotating leadership, as in swarm run (swarm.run.leadership): batteries,
        # crashes and reboots (a SENSOR flag powers the robot's brain off and on), operator orders.
        lead = sc.leadership
        self.powered = np.ones(n, dtype=bool)
        self.batteries = Batteries(lead.battery, self.world.pose[:, :2])
        self.handovers = HandoverLog(sc.leader.robot)
        self.handed = [""] * n  # why each robot last said it handed the lead on
        self._crashes = sorted(lead.crashes, key=lambda c: c.t) if lead.enabled else []
        self._restarts: list[tuple[float, int]] = []
        self._commands = sorted(lead.commands, key=lambda c: c.t) if lead.enabled else []
        self._order_seq, self._order_epoch = 0, secrets.randbits(32)
        # What each robot's odometry says, as swarm run models it (perfect: the truth).
        self.odometry = odometry_readout(
            sc, self.world, self.plant.poses0, lambda: np.random.Generator(np.random.PCG64([sc.seed, 0x0D0]))
        )
        # Every robot's range-and-bearing sensor, read only when the followers close the loop with it.
        self.sensors = range_bearing_sensors(
            sc, self.world, lambda: np.random.Generator(np.random.PCG64([sc.seed, 0x4B]))
        )

    # -- the network -------------------------------------------------------------------------------

    def _open(self) -> None:
        sc = self.scenario
        try:
            self.network = ZenohNetwork(self.options.zenoh(), lockstep=False)
            self.bus = self.network.connect()
        except zenoh.ZError as exc:
            where = self.options.connect or self.options.listen
            raise OSError(f"cannot open the world's Zenoh session on {where}: {exc}") from None
        self.drives = self.bus.subscribe(keys.drive(sc.swarm, "*"))
        self.symbols = self.bus.subscribe(keys.symbols(sc.swarm, "*"))
        self.watch = self.bus.watch(keys.presence(sc.swarm, "*"))
        self.token = self.bus.announce(keys.world(sc.swarm))
        self.inboxes = [Inbox(self.key, keys.sender) for _ in range(self.n)]  # DRIVE frames, per robot
        self.symbol_inboxes = [Inbox(self.key, keys.sender) for _ in range(self.n)]
        self.plans = self.bus.subscribe(keys.formation(sc.swarm, "*")) if self.front else None
        self.shared_drops: Counter[str] = Counter()  # about no robot of the scenario's
        self._unknown_tokens: set[str] = set()
        self._reported_drops: dict[int | None, Counter[str]] = {}
        if not authenticated(self.key):
            warn_open("swarm world")

    def _presence(self, t: float) -> None:
        for key, alive in self.watch.drain():
            robot = _robot_id(key, self.n)
            if robot is None:  # anyone can declare a token: one for no robot of ours is counted, ignored
                if alive and key not in self._unknown_tokens:
                    self.shared_drops["unknown_presence"] += 1
                (self._unknown_tokens.add if alive else self._unknown_tokens.discard)(key)
                continue
            if self.present[robot] == alive:
                continue
            self.present[robot] = alive
            self.agents[robot]["seen" if alive else "lost"].append(
                {"t": t, "distance_m": float(self.distance[robot])}
            )
            self._event({"t": t, "kind": "agent_seen" if alive else "agent_lost", "robot": robot})

    def _drives(self, t: float) -> None:
        for message in self.drives.drain():
            robot = keys.robot_of(message.key)
            if robot is None or robot >= self.n:
                self.shared_drops["unknown_robot"] += 1
                continue
            inbox = self.inboxes[robot]
            frame = inbox.accept(message.payload, message.key)  # its sender is the key's robot, or dropped
            if frame is None:
                continue
            try:
                drive = read_drive(frame)
            except ValueError:
                inbox.dropped["bad_payload"] += 1
                continue
            i = robot
            self.echo[i] = frame.epoch  # the handshake: its agent sees the run it answered is the world's
            self.drive_t[i], self.drive_v[i], self.drive_w[i] = drive.t, drive.v, drive.omega
            self.leading[i], self.calibrating[i], self.term[i] = drive.leading, drive.calibrating, drive.term
            if drive.handed and drive.handed != self.handed[i]:
                self.handed[i] = drive.handed
                self.handovers.handed(i, drive.handed)
            elif not drive.handed:
                self.handed[i] = ""
            self.agents[i]["answers"] += 1
            self.agents[i]["lag"].append(t - drive.t)

    def _publish(self, samples: ImuSamples | None, readings: RangeBearingReadings | None) -> None:
        world, sc = self.world, self.scenario
        imu: dict[int, tuple[float, float, float, float]] = {}
        if samples is not None:
            for k, robot in enumerate(samples.robot):
                ax, ay = samples.accel[k]
                imu[int(robot)] = (float(samples.t[k]), float(ax), float(ay), float(samples.gyro[k]))
        # A robot's brain knows its pose from its own odometry.
        odometry = self.odometry
        pose, body, yaw_rate = odometry.poses(), odometry.body_velocity(), odometry.yaw_rate()
        tick = round(world.t / world.dt)
        for i in range(self.n):
            seen = None
            if readings is not None and self.powered[i]:
                mine = readings.of(i)
                seen = tuple(
                    zip(mine.target.tolist(), mine.range.tolist(), mine.bearing.tolist(), strict=True)
                )
            sensor = Sensor(
                world.t,
                tuple(pose[i].tolist()),
                (float(body[i, 0]), float(body[i, 1]), float(yaw_rate[i])),
                imu.get(i),
                echo=self.echo[i],
                battery=float(self.batteries.charge[i]),
                powered=bool(self.powered[i]),
                readings=seen,
            )
            frame = sensor_frame(tick, sensor, self.epoch)
            self.bus.publish(keys.sensor(sc.swarm, i), encode(frame, self.key))

    def _end(self) -> None:
        """Tell every agent the run is over; give them a moment to leave before the hub closes."""
        sc = self.scenario
        tick = round(self.world.t / self.world.dt) + 1
        for i in range(self.n):
            end = sensor_frame(tick, Sensor(self.world.t, end=True, echo=self.echo[i]), self.epoch)
            self.bus.publish(keys.sensor(sc.swarm, i), encode(end, self.key))
        deadline = time.monotonic() + LEAVE_S
        present = {i for i in range(self.n) if self.present[i]}
        while present and time.monotonic() < deadline:
            for key, alive in self.watch.drain():
                robot = _robot_id(key, self.n)
                if robot is not None and not alive:
                    present.discard(robot)
            time.sleep(0.01)

    # -- the loop ----------------------------------------------------------------------------------

    def _wait_for_agents(self) -> float:
        """Wait until every robot's agent is present, or ``wait`` seconds; return the seconds waited."""
        start = time.monotonic()
        deadline = start + self.options.wait
        while not self.present.all() and time.monotonic() < deadline:
            self._presence(0.0)
            time.sleep(0.01)
        return time.monotonic() - start

    def _tick(self) -> None:
        world, sc, plant = self.world, self.scenario, self.plant
        t = world.t
        self._presence(t)
        self._drives(t)
        for message in self.symbols.drain():
            self._symbols(t, message.key, message.payload)
        if self.plans is not None:
            for message in self.plans.drain():
                self._plan(message.key, message.payload)
        if t + 1e-9 >= self._next_drop_check:
            self._next_drop_check += DROP_EVENTS_S
            self._drop_events(t)
        self._world_events(t)
        fresh = t - self.drive_t <= self.options.drive_timeout
        driven = self.present & fresh & self.powered
        heard = np.isfinite(self.drive_t)
        for i in np.flatnonzero((self.present & heard) & (fresh != self.answering)):
            if not fresh[i]:
                self.agents[int(i)]["silent"].append({"t": t, "distance_m": float(self.distance[i])})
            self._event({"t": t, "kind": "agent_answering" if fresh[i] else "agent_silent", "robot": int(i)})
        self.answering = fresh & heard
        self._choose_leader(t, driven)
        if self.plans is not None:
            self._follow_plan(t)
        v, w = np.zeros(self.n), np.zeros(self.n)
        t_move = t - sc.leader.warmup
        if t_move >= 0:
            follow = driven & ~self.leading & ~self.calibrating
            v[follow], w[follow] = self.drive_v[follow], self.drive_w[follow]
            lead = self.leader
            if lead is not None and not self.calibrating[lead] and not plant.motion.done:
                slot = tuple(self.plan.offsets(t)[lead]) if sc.leadership.enabled else (0.0, 0.0)
                v[lead], w[lead] = plant.motion.command(t_move, world.pose[lead], slot, lead)
        before = world.pose[:, :2].copy()
        world.step(v, w)
        self.odometry.step()
        self.distance += np.hypot(*(world.pose[:, :2] - before).T)
        readings = None if self.sensors is None else self.sensors.read(world.t, world.pose)
        samples = plant.imu.update(world.t, world.velocity[:, :2], world.pose[:, 2], world.velocity[:, 2])
        self._publish(samples, readings)
        self._record(samples, v, w, driven)

    def _choose_leader(self, t: float, driven: NDArray[np.bool_]) -> None:
        """The driven robot whose agent says it leads, the highest term first; log every change."""
        candidates = np.flatnonzero(driven & self.leading)
        lead = int(max(candidates, key=lambda i: (self.term[i], -i))) if len(candidates) else None
        term = int(self.term[lead]) if lead is not None else None
        if (lead, term) != (self.leader, self.leader_term):
            self._event({"t": t, "kind": "leader", "term": term, "robot": lead})
            self.leader, self.leader_term = lead, term
            if lead is not None:
                for record in self.handovers.took_office(t, lead, term, self.powered & self.present):
                    self._event(record)

    def _world_events(self, t: float) -> None:
        """Batteries, crashes and reboots, and the operator's orders due at ``t`` (as ``swarm run``)."""
        sc = self.scenario
        self.batteries.drain(self.world.pose[:, :2], self.world.dt, self.powered, self.leader)
        while self._crashes and self._crashes[0].t <= t:
            crash = self._crashes.pop(0)
            robot = self.leader if crash.robot < 0 else crash.robot
            if robot is None or not self.powered[robot]:
                continue
            self.powered[robot] = False
            self._event({"t": t, "kind": "crash", "robot": robot, "was_leader": robot == self.leader})
            if crash.restart > 0:
                self._restarts = sorted([*self._restarts, (t + crash.restart, robot)])
        while self._restarts and self._restarts[0][0] <= t:
            robot = self._restarts.pop(0)[1]
            self.powered[robot] = True
            self._event({"t": t, "kind": "restart", "robot": robot})
        while self._commands and self._commands[0].t <= t and self.leader is not None:
            command = self._commands.pop(0)  # the operator tells whoever leads now
            order = order_frame(command.robot, self._order_seq, t, self.key, self._order_epoch)
            self.bus.publish(keys.command(sc.swarm, self.leader), order)
            self._order_seq += 1

    def _symbols(self, t: float, key: str, payload: bytes) -> None:
        robot = keys.robot_of(key)
        if robot is None or robot >= self.n:
            self.shared_drops["unknown_robot"] += 1
            return
        frame = self.symbol_inboxes[robot].accept(payload, key)
        if self.log is None or frame is None or frame.kind != Kind.SYMBOLS:
            return
        try:
            m = decode_symbols(frame, self.codec)
        except ValueError:
            return
        s = m.symbols
        self.log.symbols(
            t, m.leader, m.term, m.seq, s.direction.tolist(), s.level.tolist(), s.magnitude.tolist()
        )

    def _plan(self, key: str, payload: bytes) -> None:
        """A ``FORMATION`` frame: a robot's plan of the slots, kept until it is the leader's (it may
        come before the leader's first drive frame says it leads). A bad one is dropped and counted:
        malformed, forged, replayed or of an older term than that robot's last (its inbox), or one no
        leader could have made (``bad_payload``)."""
        robot = keys.robot_of(key)
        if robot is None or robot >= self.n:
            self.shared_drops["unknown_robot"] += 1
            return
        inbox = self.plan_inboxes[robot]
        frame = inbox.accept(payload, key)
        if frame is None:
            return
        try:
            plan = decode_plan(frame, self.plant.offsets)
        except ValueError:
            inbox.dropped["bad_payload"] += 1
            return
        self._plans_of[robot] = (frame.term, plan)

    def _follow_plan(self, t: float) -> None:
        """Drive by the leader's plan of the slots, as its robots do (``FrontHandover.follow``): its
        latest, if of its term (another robot's moves nothing); a ``formation`` event when it changes."""
        lead = self.leader
        term, plan = self._plans_of.get(lead, (-1, self.plan)) if lead is not None else (-1, self.plan)
        if term < (self.leader_term or 0) or plan.same(self.plan):
            return
        self.plan = plan
        details = {"from": plan.frm.tolist(), "to": plan.to.tolist(), "start": plan.start}
        self._event(
            {"t": t, "kind": "formation", "term": term, "robot": lead, **details, "duration": plan.duration}
        )

    def _record(self, samples: ImuSamples | None, v: NDArray, w: NDArray, driven: NDArray[np.bool_]) -> None:
        world, log = self.world, self.log
        self._steps += 1
        if self._steps % self._pose_every == 0:
            self.trace_t.append(world.t)
            self.trace_poses.append(world.pose.copy())
            self.trace_leaders.append(-1 if self.leader is None else self.leader)
            self.trace_driven.append(driven.copy())
            self.trace_slots.append(self.plan.offsets(world.t).copy())
            if log:
                log.poses(world.t, world.pose, world.velocity)
                log.commands(world.t, v, w)
                if self.leader is not None and self.scenario.leadership.enabled:  # /formation, as swarm run
                    now = world.pose[None], np.array([self.leader]), self.trace_slots[-1][None], driven[None]
                    log.formation(world.t, formation_errors(*now)[0])
        if log:  # /roles: who leads (gold), whose brain is off or gone (grey), when either changes
            up = self.powered & self.present
            roles = (self.leader, up.tobytes())
            if roles != self._roles:
                self._roles = roles
                log.roles(world.t, self.leader, up, self._radius)
        if log and samples is not None:
            s = samples
            log.imu(world.t, s.robot, s.t, s.accel, s.gyro, s.true_accel, s.true_gyro)
        for tc, a, b, kind in world.drain_collisions():
            self._event({"t": tc, "kind": "collision", "robot": a, "other": b, "against": kind})

    def dropped(self) -> tuple[dict[int, Counter[str]], Counter[str]]:
        """What the world dropped, by reason: per robot whose keys it came on, and about none of them."""
        robots = {
            i: self.inboxes[i].dropped + self.symbol_inboxes[i].dropped + self.plan_inboxes[i].dropped
            for i in range(self.n)
        }
        return robots, self.shared_drops + self.bus.dropped()

    def _drop_events(self, t: float) -> None:
        """A ``dropped`` event for each robot (``null``: none) with drops since the last look."""
        robots, shared = self.dropped()
        now = {**robots, None: shared}
        for robot, counts in now.items():
            new = counts - self._reported_drops.get(robot, Counter())
            if new:
                self._event({"t": t, "kind": "dropped", "robot": robot, "reasons": dict(new)})
        self._reported_drops = now

    def _event(self, event: dict) -> None:
        self.records.append(event)
        self._events.write(json.dumps(event) + "\n")
        self._events.flush()
        if self.log:
            details = {k: v for k, v in event.items() if k not in ("t", "kind", "robot")}
            self.log.event(event["t"], event["kind"], event["robot"], **details)

    def _status(self) -> None:
        agents = ",".join(str(i) for i in np.flatnonzero(self.present)) or "none"
        print(
            f"t={self.world.t:.1f} s  behind {max(self.lag[-1], 0.0) if self.lag else 0.0:.3f} s  "
            f"agents {agents}  leader {self.leader}",
            flush=True,
        )

    def execute(self, live: LiveView | None = None) -> dict:
        """Wait for the agents, run to the end (or Ctrl-C), write the outputs; return the metrics.

        With ``live`` every message of the log goes to its viewers as well, even with
        ``output.log`` off (as in ``swarm run``); the world keeps its own pace
        (``options.speed``), watched or not.
        """
        from swarm.log.runlog import RunLog

        sc, world = self.scenario, self.world
        self._open()
        self.out.mkdir(parents=True, exist_ok=True)
        obstacles, robots = scene_of(sc)
        path = self.out / "run.mcap" if sc.output.log else None
        self.log = RunLog(path, live=live) if path is not None or live is not None else None
        self._radius = np.array([r["radius"] for r in robots])
        self._roles: tuple[int | None, bytes] | None = None  # (leader, who is up) as /roles last drew them
        self._events = open(self.out / "events.jsonl", "w")  # noqa: SIM115 (closed in the finally below)
        self._steps = 0
        self._next_drop_check = DROP_EVENTS_S
        self._pose_every = max(1, round(1.0 / (sc.output.pose_rate_hz * world.dt)))
        status_every = max(1, round(self.options.status_every / world.dt)) if self.options.status_every else 0
        where = self.options.connect or self.options.listen
        status, waited, wall0 = "complete", 0.0, time.monotonic()
        stop = StopRequest()
        try:
            print(
                f"{sc.name}: {'connected to' if self.options.connect else 'listening on'} {where}; "
                f"waiting for agents 0..{self.n - 1}",
                flush=True,
            )
            waited = self._wait_for_agents()
            if self.log:  # when the clock starts, not before: a viewer who joined during the wait gets it
                self.log.scene(0.0, sc.world.arena, obstacles, robots)
                self.log.poses(0.0, world.pose, world.velocity)
            missing = [i for i in range(self.n) if not self.present[i]]
            print(
                f"clock started after {waited:.2f} s" + (f"; no agent for {missing}" if missing else ""),
                flush=True,
            )
            wall0, speed = time.monotonic(), self.options.speed
            stop.install()  # from here a signal stops the loop between ticks, never mid-write
            for step in range(round(sc.duration / world.dt)):
                if stop.requested:
                    raise KeyboardInterrupt
                begin = time.monotonic()
                self._tick()
                end = time.monotonic()
                self.work.append(end - begin)
                behind = end - (wall0 + world.t / speed)
                self.lag.append(behind)
                if behind < 0:
                    time.sleep(-behind)
                if status_every and (step + 1) % status_every == 0:
                    self._status()
        except KeyboardInterrupt:
            status = "interrupted"
        finally:
            stop.restore()
        wall = time.monotonic() - wall0
        try:
            self._end()
        finally:
            self._drop_events(world.t)  # what was dropped since the last look
            self._events.close()
            metrics = self.metrics(status, waited, wall)
            (self.out / "metrics.json").write_text(strict_json(metrics, indent=2))
            self.network.close()
            if self.log:
                self.log.metrics(world.t, metrics)
                self.log.close()
        self._plot(obstacles, robots)
        return metrics

    # -- the outputs -------------------------------------------------------------------------------

    def metrics(self, status: str, waited: float, wall: float) -> dict:
        """The ``metrics.json`` document: what the world measured (see docs/processes.md)."""
        sc, world = self.scenario, self.world
        lag = np.maximum(np.array(self.lag), 0.0) if self.lag else np.zeros(1)
        work = np.array(self.work) if self.work else np.zeros(1)
        agents = {}
        for i, a in self.agents.items():
            lost = a["lost"][-1]["distance_m"] if a["lost"] and not self.present[i] else None
            answer_lag = np.array(a["lag"]) if a["lag"] else np.full(1, math.nan)
            agents[f"robot_{i}"] = {
                "seen": a["seen"],
                "lost": a["lost"],
                "silent": a["silent"],
                "present_at_end": bool(self.present[i]),
                "answers": a["answers"],
                "answer_lag_s": {"mean": float(np.mean(answer_lag)), "max": float(np.max(answer_lag))},
                "distance_m": float(self.distance[i]),
                "distance_since_lost_m": None if lost is None else float(self.distance[i] - lost),
            }
        report = {
            "scenario": sc.name,
            "seed": sc.seed,
            "duration_s": sc.duration,
            "simulated_s": world.t,
            "status": status,
            "processes": {
                "endpoint": self.options.connect or self.options.listen,
                "drive_timeout_s": self.options.drive_timeout,
                "waited_for_agents_s": waited,
            },
            "realtime": {
                "speed": self.options.speed,
                "wall_s": wall,
                "behind_max_s": float(lag.max()),
                "behind_max_at_s": float((np.argmax(lag) + 1) * world.dt),
                "behind_mean_s": float(lag.mean()),
                "behind_final_s": float(lag[-1]),
                "ticks_late": int(np.sum(lag > world.dt / self.options.speed)),
                "tick_work_ms": {
                    "mean": 1e3 * float(np.mean(work)),
                    "p99": 1e3 * float(np.percentile(work, 99)),
                    "max": 1e3 * float(np.max(work)),
                },
                "ticks": len(self.lag),
            },
            "agents": agents,
            "leaders": [
                {k: e[k] for k in ("t", "robot", "term")} for e in self.records if e["kind"] == "leader"
            ],
            "formation": self._formation(),
            **self._leadership(),
            "collisions": {kind: int(count) for kind, count in world.collision_counts.items()},
            "collisions_per_robot": {k: c.tolist() for k, c in world.robot_collision_counts.items()},
            "dropped": dropped_report(*self.dropped()),
        }
        report["summary"] = self._summary(report)
        return report

    def _errors(self) -> NDArray[np.float64]:
        """``(T, n)`` every robot's distance from its slot at each pose sample where someone led.

        NaN for the leader and robots not driven. The slots turn with the leader's true
        heading; with ``formation.frame = "start"`` and one leader they stay turned by its
        heading at the first sample (as ``swarm run``'s end-to-end error has it).
        """
        sc = self.scenario
        leaders = np.array(self.trace_leaders, dtype=np.int64)
        keep = leaders >= 0
        if not keep.any():
            return np.zeros((0, self.n))
        poses, leaders = np.array(self.trace_poses)[keep], leaders[keep]
        if sc.formation.frame == "start" and not sc.leadership.enabled:
            poses[np.arange(len(poses)), leaders, 2] = poses[0, leaders[0], 2]
        slots = np.array(self.trace_slots)[keep]
        return formation_errors(poses, leaders, slots, np.array(self.trace_driven)[keep])

    def _summary(self, report: dict) -> dict:
        """The headline numbers; docs/processes.md says which keys are ``swarm run``'s and which are not."""
        sc = self.scenario
        summary: dict = {}
        err = self._errors()
        if not sc.leadership.enabled:  # swarm run's one-leader summary: end-to-end is the part the world sees
            per = [np.sqrt(np.mean(e[~np.isnan(e)] ** 2)) for e in err.T if (~np.isnan(e)).any()]
            summary["end_to_end_rms_m"] = float(np.mean(per)) if per else math.nan
        if "leadership" in report:
            rms, worst = (report["leadership"]["formation"][k] for k in ("rms_m", "max_m"))
        else:  # the same measure as leadership.formation: the followers' mean error at each sample
            err = err[~np.isnan(err).all(axis=1)]
            mean = np.nanmean(err, axis=1) if len(err) else np.zeros(0)
            rms = float(np.sqrt(np.mean(mean**2))) if len(mean) else math.nan
            worst = float(mean.max()) if len(mean) else math.nan
        summary.update(
            formation_rms_m=rms,
            formation_max_m=worst,
            robot_collisions=report["collisions"]["robot"],
            obstacle_collisions=report["collisions"]["obstacle"],
            handovers=len(self.handovers.records),
            realtime_behind_max_s=report["realtime"]["behind_max_s"],
        )
        return summary

    def _formation(self) -> dict:
        """Each follower's distance from its slot around the leader of the moment (its true pose)."""
        err = self._errors()
        out = {}
        for i in range(self.n):
            e = err[:, i][~np.isnan(err[:, i])]
            if len(e):
                out[f"robot_{i}"] = {
                    "samples": len(e),
                    "rms_m": float(np.sqrt(np.mean(e**2))),
                    "max_m": float(e.max()),
                    "final_m": float(e[-1]),
                }
        return out

    def _leadership(self) -> dict:
        """As ``swarm run`` reports it: formation error, handovers and their cost (``leadership``)."""
        sc = self.scenario
        leaders = np.array(self.trace_leaders, dtype=np.int64)
        keep = leaders >= 0
        if not sc.leadership.enabled or not keep.any():
            return {}
        t, poses = np.array(self.trace_t)[keep], np.array(self.trace_poses)[keep]
        slots = np.array(self.trace_slots)[keep]
        period = 1.0 / sc.output.pose_rate_hz
        report = leadership_metrics(
            t,
            poses,
            leaders[keep],
            slots,
            np.array(self.trace_driven)[keep],
            self.handovers.records,
            sc.leadership.transient_s,
            sc.leadership.recovery_margin,
            period,
            sc.leadership.rejoin_m,
        )
        return {"leadership": report}

    def _plot(self, obstacles: list[dict], robots: list[dict]) -> None:
        if not (self.scenario.output.plot and self.trace_t):
            return
        from swarm.plots.figures import plot_run

        leaders = np.array(self.trace_leaders, dtype=np.int64)
        known = np.flatnonzero(leaders >= 0)
        if len(known):  # who led last, where no one led (plot_run needs a robot at every pose)
            last = np.maximum(np.searchsorted(known, np.arange(len(leaders)), "right") - 1, 0)
            leaders = leaders[known[last]]
        else:
            leaders[:] = self.scenario.leader.robot
        sc = self.scenario
        plot_run(
            self.out / "trajectory.png",
            f"{sc.name}, every robot's brain in its own process",
            sc.world.arena,
            obstacles,
            robots,
            np.array(self.trace_poses),
            sc.leader.robot,
            {},
            leaders=leaders,
        )


def _robot_id(key: str, n: int) -> int | None:
    """The robot of a presence key, if it is one of the ``n`` robots."""
    robot = keys.presence_robot(key)
    return robot if robot is not None and robot < n else None
