"""Scenario files: what a run is, declared in TOML and validated on load.

A scenario says what the world is (arena, obstacles), which robots there are
(kinematics, limits, start poses), who leads and how it moves, the formation,
the IMU, the codec, the estimator, the follower controller, the duration and
the seed. Every table maps onto a frozen dataclass below; :mod:`swarm.scenario.schema`
rejects unknown keys and wrong types with one line naming the file and key.

Shipped scenarios live in the ``scenarios`` package (``scenarios/*.toml``) and
are found by name; any other path to a TOML file works too, and so does a
mapping built in Python (checked as strictly). :func:`to_toml` writes a
scenario back as a file (``swarm show``); ``docs/scenario-keys.md`` lists
every key (:mod:`swarm.scenario.reference`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from agents.eightstar import StarCodec
from agents.election import ElectionConfig
from agents.estimator import EstimatorConfig
from agents.formation import SHAPES
from comms import checks, keys
from comms.faults import FaultSpec
from comms.zenoh_config import ZenohConfig
from swarm.scenario.schema import ScenarioError, build
from swarm.sim.kinematics import AckermannLimits, DiffDriveLimits

KINDS = ("diff", "ackermann")

MAX_ROBOTS = 10_000
"""Most robots a scenario may have: every robot is a brain, a body and a bus, and past this a
run neither fits in memory nor ends (``count = 10000000`` is a typo, not an experiment)."""

MAX_STEPS = 10_000_000
"""Most ticks (``duration / world.dt``) a run may take: at a few thousand ticks a second for a
small swarm this is already an hour or more of wall time; beyond it ``dt`` or ``duration`` is a typo."""

MIN_SIZE = 1e-3
"""Smallest robot radius (metres) and mass (kilograms): no robot is smaller, and pymunk's moment of
inertia of a far smaller disc underflows to 0, which its step refuses."""

MAX_SUBSTEPS = 1_000
"""Most physics substeps per tick: a thousand already resolves contacts far below a millimetre."""

MAX_DIRECTIONS = 1024
"""Most rays of the star: the encoder projects every sample on every ray, and past 1024 rays
(under 0.4° apart) that costs far more than the 10 direction bits a symbol then carries buy."""


@dataclass(frozen=True)
class ObstacleSpec:
    """A static obstacle: ``circle`` (x, y, radius) or ``polygon`` (vertices).

    Args:
        kind: ``circle`` or ``polygon``.
        x: a circle's centre, x, m.
        y: a circle's centre, y, m.
        radius: a circle's radius, m.
        vertices: a polygon's corners ``[x, y]`` in order (at least 3), m.
    """

    kind: str
    x: float = 0.0
    y: float = 0.0
    radius: float = 0.0
    vertices: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        if self.kind == "circle" and not self.radius > 0:
            raise ValueError("a circle obstacle needs a positive radius")
        if self.kind == "polygon" and len(self.vertices) < 3:
            raise ValueError("a polygon obstacle needs at least 3 vertices")
        if self.kind not in ("circle", "polygon"):
            raise ValueError(f"obstacle kind must be 'circle' or 'polygon', got {self.kind!r}")


@dataclass(frozen=True)
class WorldSpec:
    """The arena (metres, walls all round), its obstacles and the physics step.

    Args:
        arena: width and height of the walled arena, m.
        dt: one tick of the simulation (physics, brains, bus), s.
        substeps: physics substeps per tick.
        friction: the floor's friction coefficient μ, which limits how hard a robot can push.
        obstacles: static circles and polygons.
    """

    arena: tuple[float, float] = (40.0, 40.0)
    dt: float = 0.01
    substeps: int = 2
    friction: float = 0.8
    obstacles: tuple[ObstacleSpec, ...] = ()

    def __post_init__(self) -> None:
        if min(self.arena) <= 0 or self.dt <= 0 or self.substeps < 1 or self.friction <= 0:
            raise ValueError("arena sides, dt and friction must be positive and substeps at least 1")
        checks.positive("dt", self.dt)
        if self.substeps > MAX_SUBSTEPS:
            raise ValueError(f"substeps must be at most {MAX_SUBSTEPS:,} (MAX_SUBSTEPS), got {self.substeps}")


@dataclass(frozen=True)
class RobotSpec:
    """One robot, or ``count`` identical ones.

    ``limits`` holds the kinematic limits of the kind (``diff``: track_width,
    max_wheel_speed, max_wheel_accel; ``ackermann``: wheelbase, max_steer,
    max_steer_rate, max_speed, min_speed, max_accel), checked against the kind.
    ``start`` is ``[x, y, θ]``; followers without one start in their slot.

    Args:
        kind: the kinematics, ``diff`` (differential drive) or ``ackermann`` (car-like).
        count: how many identical robots this entry stands for.
        name: shown in the plots and the log (default ``robot_<id>``).
        start: start pose ``[x, y, θ]`` (none: a follower starts in its slot), m and rad.
        radius: the robot's disc, m.
        mass: the robot's mass, kg.
        limits: the kind's kinematic limits (the ``robots[].limits`` tables below).
        odometry: whether its brain has wheel odometry (false: a person carrying the IMU; with
            ``estimator.mode = "odometry"`` its estimator is then ``fused``, the IMU alone).
    """

    kind: str = "diff"
    count: int = 1
    name: str = ""
    start: tuple[float, float, float] | None = None
    radius: float = 0.2
    mass: float = 5.0
    limits: dict = field(default_factory=dict)
    odometry: bool = True

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if self.count < 1 or self.radius <= 0 or self.mass <= 0:
            raise ValueError("count must be at least 1 and radius and mass positive")
        if self.count > MAX_ROBOTS:
            raise ValueError(f"count must be at most {MAX_ROBOTS:,} (MAX_ROBOTS), got {self.count}")
        if self.radius < MIN_SIZE or self.mass < MIN_SIZE:
            raise ValueError(f"radius and mass must be at least {MIN_SIZE:g} (MIN_SIZE)")
        if self.count > 1 and self.start is not None:
            raise ValueError("robots with count > 1 cannot share one start pose")
        if not isinstance(self.odometry, bool):
            raise ValueError(f"odometry must be true or false, got {self.odometry!r}")


@dataclass(frozen=True)
class LeaderSpec:
    """Who leads at start, how long it stands still first, and how it moves.

    ``motion`` is a table with ``kind`` (``route``, ``pattern``, ``random_walk``,
    ``scripted``) and that kind's parameters (see :mod:`swarm.sim.motion`).

    Args:
        robot: the robot that leads at start (an id, 0-based).
        warmup: the leader stands still this long first (its IMU calibrates), s.
        motion: how the leader moves: ``kind`` and that kind's parameters
            (:func:`swarm.sim.motion.make_motion`).
    """

    robot: int = 0
    warmup: float = 2.0
    motion: dict = field(default_factory=lambda: {"kind": "pattern", "name": "spiral", "size": 8.0})


@dataclass(frozen=True)
class FormationSpec:
    """The formation (see :mod:`agents.formation`).

    ``frame = "leader"``: the offsets turn with the leader's heading (a
    formation). ``frame = "start"``: they stay fixed in the leader's start
    frame, so each follower replays the leader's path shifted by its offset
    (the reference paper's experiments).

    Args:
        shape: ``line``, ``column``, ``wedge``, ``circle`` or ``custom`` (then ``offsets``).
        spacing: distance between neighbouring slots, m.
        offsets: for ``custom``, each follower's slot ``[x, y]`` in the leader's frame, m.
        frame: ``leader`` (the slots turn with the leader) or ``start`` (fixed in its start frame).
        handover: ``keep`` (every robot keeps its slot through a handover) or ``front`` (the new
            leader takes the front slot, the others the slots of least motion).
    """

    shape: str = "wedge"
    spacing: float = 1.2
    offsets: tuple[tuple[float, float], ...] = ()
    frame: str = "leader"
    handover: str = "keep"

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"shape must be one of {', '.join(SHAPES)}, got {self.shape!r}")
        checks.positive("spacing", self.spacing)
        if self.frame not in ("leader", "start"):
            raise ValueError(f"frame must be 'leader' or 'start', got {self.frame!r}")
        if self.handover not in ("keep", "front"):
            raise ValueError(f"handover must be 'keep' or 'front', got {self.handover!r}")


@dataclass(frozen=True)
class ImuSpec:
    """The IMU of every robot: ``datasheet`` (MPU-6050 noise and bias) or ``noiseless``.

    ``noise_scale`` multiplies every noise and bias term of the preset (0 is
    noiseless, 2 a part twice as bad), so experiments can sweep the noise level.

    Args:
        preset: ``datasheet`` (the MPU-6050's noise and bias) or ``noiseless``.
        rate_hz: samples per second, at most one a tick, Hz.
        gyro: whether the IMU has a gyro (``estimator.mode = "fused"`` needs one).
        noise_scale: multiplies every noise and bias term of the preset (0: noiseless).
    """

    preset: str = "datasheet"
    rate_hz: float = 10.0
    gyro: bool = True
    noise_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.preset not in ("datasheet", "noiseless"):
            raise ValueError(f"preset must be 'datasheet' or 'noiseless', got {self.preset!r}")
        if not self.rate_hz > 0:
            raise ValueError("rate_hz must be positive")
        if not self.noise_scale >= 0:
            raise ValueError("noise_scale must be >= 0")


@dataclass(frozen=True)
class OdometrySpec:
    """Every wheeled robot's wheel odometry: what its brain knows of its own pose.

    ``perfect`` hands each brain its true pose (the simulator's truth, as
    before odometry was modelled); ``typical`` dead-reckons from encoders with
    a TurtleBot3-class robot's resolution, slip and uncalibrated systematic
    errors (:mod:`swarm.sim.odometry`, docs/sensing.md), so a follower's own
    localisation drifts as a real one's does.

    Args:
        preset: ``typical`` (modelled wheel odometry, the default) or ``perfect`` (the true pose).
    """

    preset: str = "typical"

    def __post_init__(self) -> None:
        if self.preset not in ("perfect", "typical"):
            raise ValueError(f"preset must be 'perfect' or 'typical', got {self.preset!r}")


@dataclass(frozen=True)
class RangeBearingSpec:
    """Every robot's range-and-bearing sensor (:mod:`swarm.sim.range_bearing`, docs/sensing.md).

    Read only when ``follower.correction = "range_bearing"``.

    Args:
        preset: ``typical`` (a UWB module: ±10 cm, 5°, 20 m, 5 % lost), ``epuck`` (the e-puck
            board) or ``perfect``.
        rate_hz: readings per second, Hz.
    """

    preset: str = "typical"
    rate_hz: float = 10.0

    def __post_init__(self) -> None:
        if self.preset not in ("perfect", "typical", "epuck"):
            raise ValueError(f"preset must be 'perfect', 'typical' or 'epuck', got {self.preset!r}")
        checks.positive("rate_hz", self.rate_hz)


@dataclass(frozen=True)
class CodecSpec:
    """The eight-star codec every robot uses (see :class:`agents.eightstar.StarCodec`).

    Args:
        directions: rays of the star (8 in the paper), at most 1024.
        bits: magnitude bits of a symbol (1 to 16).
        feedback: carry each symbol's error into the next (error feedback).
    """

    directions: int = 8
    bits: int = 8
    feedback: bool = True

    def __post_init__(self) -> None:
        if self.directions > MAX_DIRECTIONS:
            raise ValueError(
                f"directions must be at most {MAX_DIRECTIONS} (MAX_DIRECTIONS), got {self.directions}"
            )
        StarCodec(directions=self.directions, bits=self.bits, feedback=self.feedback)  # its own checks


@dataclass(frozen=True)
class EstimatorSpec:
    """The leader's estimator (see :mod:`agents.estimator`).

    ``calibrate_s`` must fit in the leader's warm-up at rest; the default uses
    all but its last sample period.

    Args:
        mode: ``odometry`` (the default: a wheeled robot's odometry fused with its gyro and
            accelerometer, and its own pose its wheels' travel along its gyro's heading),
            ``fused`` (rotated by the gyro-integrated heading; a leader with no wheels, a person)
            or ``paper`` (body frame as measured).
        calibrate_s: the at-rest window in which the leader estimates its IMU's biases, s.
    """

    mode: str = "odometry"
    calibrate_s: float = 1.9

    def __post_init__(self) -> None:
        EstimatorConfig(self.mode, self.calibrate_s)  # its own checks


@dataclass(frozen=True)
class FollowerSpec:
    """The followers' tracking controller (see :mod:`agents.pursuit`).

    Args:
        lookahead_s: how far ahead along the slot's velocity a follower aims, s.
        min_lookahead: shortest lookahead distance, m.
        gain: along-track gain, 1/s.
        heading_gain: turn rate per radian of heading error when turning in place, 1/s.
        correction: ``none`` (the paper's open loop: the slot from the symbols alone) or
            ``range_bearing`` (the slot moved by where the follower's range-and-bearing sensor
            sees its leader, against where the symbols say it is).
        correction_tau: how slowly that correction follows the readings, s (5: a follower's own
            pose drifts by centimetres a minute, a UWB bearing is 5° off each reading).
    """

    lookahead_s: float = 0.8
    min_lookahead: float = 0.4
    gain: float = 1.0
    heading_gain: float = 2.0
    correction: str = "none"
    correction_tau: float = 5.0

    def __post_init__(self) -> None:
        if self.correction not in ("none", "range_bearing"):
            raise ValueError(f"correction must be 'none' or 'range_bearing', got {self.correction!r}")
        checks.positive("correction_tau", self.correction_tau)


@dataclass(frozen=True)
class CommsSpec:
    """How the robots talk.

    Args:
        transport: ``zenoh`` (one Zenoh session per robot, on loopback by
            default) or ``local`` (the in-process network: same contract, faster).
        key: the swarm's secret; when set, every frame carries a truncated
            HMAC-SHA256 tag and untagged or forged frames are dropped.
        keyframe_every: the leader sends a keyframe after this many samples (0: never), samples.
        faults: what goes wrong on the way (see :class:`comms.faults.FaultSpec`).
        zenoh: Zenoh settings (the ``comms.zenoh`` table below, :class:`comms.zenoh_config.ZenohConfig`).
    """

    transport: str = "zenoh"
    key: str = ""
    keyframe_every: int = 10
    faults: FaultSpec = field(default_factory=FaultSpec)
    zenoh: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.transport not in ("zenoh", "local"):
            raise ValueError(f"transport must be 'zenoh' or 'local', got {self.transport!r}")
        if self.keyframe_every < 0:
            raise ValueError("keyframe_every must be >= 0")


@dataclass(frozen=True)
class CrashSpec:
    """A robot that fails at ``t``: ``robot = -1`` means whoever leads then.

    It stops (its brain, its bus and its presence go); with ``restart > 0`` it
    comes back that many seconds later, as a follower that has kept its term.

    Args:
        t: when it fails, s.
        robot: which robot fails (-1: whoever leads then).
        restart: it comes back this long after failing (0: never), s.
    """

    t: float
    robot: int = -1
    restart: float = 0.0

    def __post_init__(self) -> None:
        checks.nonnegative("t", self.t)
        checks.whole("robot", self.robot, least=-1)
        checks.nonnegative("restart", self.restart)


@dataclass(frozen=True)
class CommandSpec:
    """An operator's command at ``t``: hand the lead to ``robot``.

    Args:
        t: when the command is given, s.
        robot: the robot to hand the lead to.
    """

    t: float
    robot: int

    def __post_init__(self) -> None:
        checks.nonnegative("t", self.t)
        checks.whole("robot", self.robot)


@dataclass(frozen=True)
class BatterySpec:
    """Batteries as a fraction of full charge, drained by time and by distance driven.

    Args:
        start: charge at start; one value for all, or use ``starts``, fraction.
        starts: per robot, overriding ``start``, fraction.
        per_s: drain per second (electronics, radio), fraction.
        per_m: drain per metre driven, fraction.
        leader_per_s: extra drain per second while leading (it broadcasts), fraction.
        low: below this the leader hands over (reason ``battery``), fraction.
    """

    start: float = 1.0
    starts: tuple[float, ...] = ()
    per_s: float = 0.0005
    per_m: float = 0.002
    leader_per_s: float = 0.0
    low: float = 0.2


@dataclass(frozen=True)
class LeadershipSpec:
    """Who may lead and when leadership moves.

    With ``enabled`` every robot runs the election of :mod:`agents.election`
    from the start (the scenario's ``leader.robot`` starts best placed and
    usually wins the first term), and the lead moves on a schedule
    (``rotate_every`` seconds, round robin), on low battery, on a crash, on a
    command, or to a robot nearer the goal (``goal``, by more than
    ``goal_margin`` metres).

    Args:
        enabled: run elections and move the lead (off: ``leader.robot`` leads throughout).
        election: how the election behaves (see :class:`agents.election.ElectionConfig`).
        rotate_every: hand the lead to the next robot this often (0: never), s.
        battery: the robots' batteries; a leader low on charge hands over.
        crashes: robots that fail (and maybe come back).
        commands: an operator's handover commands.
        goal: hand the lead to the robot nearest this point ``[x, y]`` (none: no goal), m.
        goal_margin: only to a robot nearer the goal than the leader by more than this, m.
        transient_s: a handover's transient is the peak formation error this long after it, s.
        recovery_margin: a handover has recovered once the mean formation error is back within this
            of its level just before the handover, m.
        rejoin_m: a robot back from a reboot counts in the formation error once it is this near its
            slot (``formation_all`` counts it from the reboot), m.
    """

    enabled: bool = False
    election: ElectionConfig = field(default_factory=ElectionConfig)
    rotate_every: float = 0.0
    battery: BatterySpec = BatterySpec()
    crashes: tuple[CrashSpec, ...] = ()
    commands: tuple[CommandSpec, ...] = ()
    goal: tuple[float, float] | None = None
    goal_margin: float = 2.0
    transient_s: float = 10.0
    recovery_margin: float = 0.1
    rejoin_m: float = 0.5

    def __post_init__(self) -> None:
        checks.nonnegative("rotate_every", self.rotate_every)
        checks.nonnegative("goal_margin", self.goal_margin)
        checks.positive("transient_s", self.transient_s)
        checks.positive("recovery_margin", self.recovery_margin)
        checks.positive("rejoin_m", self.rejoin_m)


@dataclass(frozen=True)
class OutputSpec:
    """What a run writes besides ``metrics.json``.

    Args:
        plot: write ``trajectory.png``.
        gif: write ``run.gif``, an animation (slow to draw).
        log: write ``run.mcap``, the run's log (``swarm replay``, Foxglove).
        pose_rate_hz: how often the log records every robot's pose, Hz.
    """

    plot: bool = True
    gif: bool = False
    log: bool = True
    pose_rate_hz: float = 20.0

    def __post_init__(self) -> None:
        checks.positive("pose_rate_hz", self.pose_rate_hz)


@dataclass(frozen=True)
class Scenario:
    """A whole scenario.

    Args:
        name: names the scenario and its output folder (``out/NAME``).
        description: one line saying what the scenario is.
        robots: the robots, in id order (an entry with ``count`` stands for several).
        duration: simulated length of a run, s; longer than ``leader.warmup``, or nothing is tracked.
        seed: seeds the run's one random generator (IMU noise, faults, random walks).
        swarm: the swarm's name, a chunk of every Zenoh key (``swarm/<swarm>/...``).
        world: the arena and the physics.
        leader: who leads at start and how it moves.
        formation: where the followers stand.
        imu: every robot's IMU.
        odometry: every robot's wheel odometry.
        range_bearing: every robot's range-and-bearing sensor.
        codec: the eight-star codec.
        estimator: the leader's estimator.
        follower: the followers' tracking controller.
        comms: the transport, the key, keyframes, faults and Zenoh settings.
        leadership: elections and handovers.
        output: what a run writes.
    """

    name: str
    description: str
    robots: tuple[RobotSpec, ...]
    duration: float = 60.0
    seed: int = 0
    swarm: str = "demo"
    world: WorldSpec = WorldSpec()
    leader: LeaderSpec = LeaderSpec()
    formation: FormationSpec = FormationSpec()
    imu: ImuSpec = ImuSpec()
    odometry: OdometrySpec = OdometrySpec()
    range_bearing: RangeBearingSpec = RangeBearingSpec()
    codec: CodecSpec = CodecSpec()
    estimator: EstimatorSpec = EstimatorSpec()
    follower: FollowerSpec = FollowerSpec()
    comms: CommsSpec = CommsSpec()
    leadership: LeadershipSpec = LeadershipSpec()
    output: OutputSpec = OutputSpec()
    source: str = field(default="", init=False, compare=False)
    """The file it was loaded from, for error messages (not a key of the file)."""

    def __post_init__(self) -> None:
        checks.positive("duration", self.duration)
        checks.whole("seed", self.seed)  # numpy's generators take no negative seed
        if not self.robots:
            raise ValueError("a scenario needs at least one robot")
        if self.robot_count > MAX_ROBOTS:
            raise ValueError(
                f"{self.robot_count:,} robots; a scenario may have at most {MAX_ROBOTS:,} (MAX_ROBOTS)"
            )
        if self.imu.rate_hz > 1.0 / self.world.dt * (1 + 1e-9):
            raise ValueError(
                f"imu.rate_hz {self.imu.rate_hz:g} is above the tick rate 1 / world.dt = "
                f"{1.0 / self.world.dt:g} Hz: the IMUs are read at most once a tick"
            )
        steps = self.duration / self.world.dt
        if steps > MAX_STEPS:
            raise ValueError(
                f"duration / world.dt is {steps:.3g} ticks; a run may take at most {MAX_STEPS:,} "
                "(MAX_STEPS): shorten duration or raise world.dt"
            )
        try:  # the swarm's name is a chunk of every key: refused here, not mid-run
            keys.symbols(self.swarm, 0)
        except ValueError as exc:
            raise ValueError(f"swarm {self.swarm!r} cannot name the swarm's keys: {exc}") from None
        if self.estimator.calibrate_s > self.leader.warmup:
            raise ValueError(
                f"estimator.calibrate_s ({self.estimator.calibrate_s} s) must not exceed "
                f"leader.warmup ({self.leader.warmup} s): the leader calibrates at rest"
            )
        n = self.robot_count
        if not 0 <= self.leader.robot < n:
            raise ValueError(f"leader.robot {self.leader.robot} is not one of the {n} robots")
        lead = self.leadership
        for i, crash in enumerate(lead.crashes):
            if crash.robot >= n:
                raise ValueError(
                    f"leadership.crashes[{i}].robot {crash.robot} is not one of the {n} robots "
                    f"(0..{n - 1}, or -1 for whoever leads then)"
                )
        for i, command in enumerate(lead.commands):
            if command.robot >= n:
                raise ValueError(
                    f"leadership.commands[{i}].robot {command.robot} is not one of the {n} robots "
                    f"(0..{n - 1})"
                )
        if lead.battery.starts and len(lead.battery.starts) != n:
            raise ValueError(
                f"leadership.battery.starts has {len(lead.battery.starts)} values for {n} robots"
            )

    @property
    def robot_count(self) -> int:
        """Number of robots once ``count`` is expanded."""
        return sum(r.count for r in self.robots)

    def expanded_robots(self) -> list[RobotSpec]:
        """One spec per robot, in id order."""
        return [spec for spec in self.robots for _ in range(spec.count)]


def shipped(folder: str = "") -> dict[str, Path]:
    """The TOML files shipped in ``scenarios/<folder>``, by name (by default the scenarios)."""
    files = resources.files("scenarios")
    if folder:
        files = files / folder
    return {Path(p.name).stem: Path(str(p)) for p in files.iterdir() if p.name.endswith(".toml")}


def parse_value(text: str) -> Any:
    """A command-line value: TOML, or the bare text as a string (``--set imu.preset=noiseless``)."""
    text = text.strip()
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def toml_value(value: Any) -> str:
    """A Python value as TOML text, for a ``KEY=VALUE`` override (what :func:`parse_value` reads back).

    Numpy scalars are numbers; tuples and other sequences are arrays.

    >>> toml_value([1, 2.5, True, "a"])
    '[1, 2.5, true, "a"]'
    >>> toml_value({"kind": "route", "speed": 0.4})
    '{"kind" = "route", "speed" = 0.4}'
    >>> parse_value(toml_value([float("inf"), {"x": -3}]))
    [inf, {'x': -3}]
    >>> parse_value(toml_value("tab\\there, del \\x7f")) == "tab\\there, del \\x7f"
    True
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        v = float(value)
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(value, str):  # JSON escapes what TOML's basic strings must, but for DEL
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {toml_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, Sequence):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise ScenarioError(f"cannot write {value!r} as TOML")


def to_toml(scenario: Scenario) -> str:
    """``scenario`` as a TOML file that :func:`load` reads back to an equal scenario (``swarm show``).

    Every key is written, defaults included (what a run of it uses), in the
    spec's order: its tables as TOML tables, arrays of them as arrays of tables,
    free-form tables (``limits``, ``motion``, ``zenoh``) inline. A key whose
    value is none (no start pose, no goal) is left out, which is how a file says none.

    >>> sc = load({"name": "t", "description": "d", "robots": [{"start": [1, 2, 0]}]})
    >>> print(to_toml(sc).split("\\n[world]")[0])
    name = "t"
    description = "d"
    duration = 60.0
    seed = 0
    swarm = "demo"
    <BLANKLINE>
    [[robots]]
    kind = "diff"
    count = 1
    name = ""
    start = [1.0, 2.0, 0.0]
    radius = 0.2
    mass = 5.0
    limits = {}
    odometry = true
    <BLANKLINE>
    >>> load(tomllib.loads(to_toml(sc))) == sc
    True
    """
    lines: list[str] = []
    _write_table(scenario, "", lines)
    return "\n".join(lines) + "\n"


def _write_table(spec: Any, prefix: str, lines: list[str]) -> None:
    """The keys of the dataclass ``spec`` as ``key = value`` lines, then its tables under ``[prefix.key]``."""
    tables: list[tuple[str, Sequence[Any], bool]] = []
    for f in dataclasses.fields(spec):
        value = getattr(spec, f.name)
        if not f.init:
            continue
        if value is None:
            if f.default is not None:  # a schema this writer does not know: better refused than lost
                raise ScenarioError(f"cannot write '{prefix}{f.name}' = none as TOML")
            continue
        if dataclasses.is_dataclass(value):
            tables.append((f.name, [value], False))
        elif isinstance(value, tuple) and value and all(dataclasses.is_dataclass(v) for v in value):
            tables.append((f.name, value, True))
        else:
            lines.append(f"{f.name} = {toml_value(value)}")
    for name, specs, array in tables:
        for item in specs:
            lines += ["", f"[[{prefix}{name}]]" if array else f"[{prefix}{name}]"]
            _write_table(item, f"{prefix}{name}.", lines)


MAPPING = "<mapping>"
"""What errors name as the file of a scenario given as a mapping (``load({...})``)."""


def _plain(value: Any, where: str, key: str = "") -> Any:
    """A Python value as TOML reads one: tables as dicts, arrays as lists, numbers as ``int``/``float``.

    Tuples and numpy arrays and scalars are accepted; anything TOML cannot hold
    (``None``, an object) is refused naming the key, as a file's typo would be.
    """
    if hasattr(value, "tolist") and not isinstance(value, str):  # numpy arrays and scalars
        value = value.tolist()
    if isinstance(value, Mapping):
        table = {}
        for name, item in value.items():
            if not isinstance(name, str):
                raise ScenarioError(f"{where}: key {name!r} of '{key or 'the top level'}' is not a string")
            table[name] = _plain(item, where, f"{key}.{name}" if key else name)
        return table
    if isinstance(value, list | tuple):
        return [_plain(item, where, f"{key}[{i}]") for i, item in enumerate(value)]
    if isinstance(value, bool | str):
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    hint = "; leave the key out for none" if value is None else ""
    raise ScenarioError(
        f"{where}: '{key}' is {value!r}, not a TOML value (a number, string, boolean, array or table){hint}"
    )


def _read(name_or_path: str | Path) -> tuple[Path, dict]:
    """The path of a shipped name or a file, and its tables."""
    path = Path(name_or_path)
    if not path.suffix and str(name_or_path) in shipped():
        path = shipped()[str(name_or_path)]
    if not path.exists():
        raise ScenarioError(
            f"{name_or_path}: no such scenario file or shipped scenario "
            f"(shipped: {', '.join(sorted(shipped()))})"
        )
    try:
        return path, tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:  # a folder, no permission, a binary file
        raise ScenarioError(f"{path}: cannot read: {exc}") from None


def check_tracking(scenario: Scenario, duration: float | None = None) -> None:
    """Refuse a run that ends before the leader moves: every error of it would be 0, which looks perfect.

    ``duration`` is the run's (``--duration``), if not the scenario's own.

    Raises:
        ScenarioError: the run is no longer than ``leader.warmup``.
    """
    length = scenario.duration if duration is None else duration
    warmup = scenario.leader.warmup
    if not length > warmup:
        raise ScenarioError(
            f"{scenario.source or scenario.name}: a run of {length:g} s does not outlast leader.warmup "
            f"({warmup:g} s, the leader standing still): nothing would be tracked; give a longer duration"
        )


def _override(data: dict, assignment: str, path: Path | str) -> None:
    """Apply ``dotted.key=value`` (value in TOML syntax, or a bare string) to the raw table."""
    key, sep, text = assignment.partition("=")
    if not sep or not key.strip():
        raise ScenarioError(f"{path}: override {assignment!r} is not KEY=VALUE")
    value = parse_value(text)
    *parents, leaf = key.strip().split(".")
    table = data
    for i, part in enumerate(parents):
        table = table.setdefault(part, {})
        if not isinstance(table, dict):
            raise ScenarioError(f"{path}: override {key!r}: '{'.'.join(parents[: i + 1])}' is not a table")
    table[leaf] = value


def load(source: str | Path | Mapping[str, Any], overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Load a shipped scenario by name, a TOML file by path, or a mapping, with ``KEY=VALUE`` overrides.

    A mapping holds what a file would (its tables as mappings, arrays as lists
    or tuples) and is checked as strictly; errors name it :data:`MAPPING`.
    Overrides are applied to the tables before validation, so a mistyped key
    is reported like a typo in the file.

    >>> sc = load({"name": "t", "description": "d", "robots": [{"kind": "diff"}]}, ["duration=5"])
    >>> sc.duration, sc.source
    (5.0, '<mapping>')
    >>> load({"name": "t", "description": "d", "robots": [{"knid": "diff"}]})  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    swarm.scenario.schema.ScenarioError: <mapping>: unknown key 'robots[0].knid' (expected one of: kind, ...)

    Raises:
        ScenarioError: unknown name, unreadable or invalid TOML, a value TOML cannot hold, or a
            schema error.
    """
    if isinstance(source, Mapping):
        path: Path | str = MAPPING
        data = _plain(source, MAPPING)
    else:
        path, data = _read(source)
    for assignment in overrides:
        _override(data, assignment, path)
    scenario = build(Scenario, data, path)
    for i, spec in enumerate(scenario.robots):
        build(LIMITS[spec.kind], spec.limits, path, f"robots[{i}].limits")
    build(ZenohConfig, scenario.comms.zenoh, path, "comms.zenoh")
    object.__setattr__(scenario, "source", str(path))
    return scenario


LIMITS = {"diff": DiffDriveLimits, "ackermann": AckermannLimits}
"""The schema of ``robots[].limits``, by the robot's kind."""


def zenoh_config(scenario: Scenario) -> ZenohConfig:
    """The Zenoh settings of a scenario (checked when the file was loaded).

    A scenario's robots are Zenoh *peers* by default (each listens on its own
    loopback port and connects to the others, multicast scouting off), unless
    the scenario names a router or a config file, whose sessions are clients.
    """
    settings = dict(scenario.comms.zenoh)
    if "router" not in settings and "config_file" not in settings:
        settings.setdefault("mode", "peer")
    return ZenohConfig(**settings)


def star_codec(scenario: Scenario) -> StarCodec:
    """The codec the scenario's swarm agreed on (``[codec]``)."""
    c = scenario.codec
    return StarCodec(directions=c.directions, bits=c.bits, feedback=c.feedback)


def robot_limits(spec: RobotSpec) -> DiffDriveLimits | AckermannLimits:
    """The kinematic limits of a robot spec (checked against its kind when the file was loaded)."""
    return LIMITS[spec.kind](**spec.limits)
