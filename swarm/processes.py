"""Robots in their own processes: the keys and frames between the world and its agents, and the CLI.

``swarm world`` runs the physics (world, IMUs, the leader's motion source) in
real time and is the Zenoh hub; each ``swarm agent`` runs one robot's brain
(:class:`agents.robot.RobotAgent`) in a process of its own, on this machine or
another, as a client of that hub (or of a Zenoh router both connect to). What
crosses between them, per robot, every world tick (``dt``, 10 ms by default)::

    world → agent   swarm/<swarm>/robot/<id>/sensor   SENSOR frame (below)
    agent → world   swarm/<swarm>/robot/<id>/drive    DRIVE frame, answering the latest SENSOR
    agent           swarm/<swarm>/presence/<id>       its liveliness token, while it runs
    world           swarm/<swarm>/world               the world's liveliness token

and between the agents themselves, straight over Zenoh, what they send
in-process too: the leader's symbols and keyframes, and election traffic.

**SENSOR** (sender :data:`WORLD_SENDER`, seq the tick, stamp the tick time),
payload big-endian: ``u8 flags`` (bit 0: an IMU sample is included; bit 1: end
of run, nothing else is valid), ``f64 t`` (the tick time), ``f64 x, y, θ`` (the
robot's pose from odometry, which in the simulator is the truth), ``f64 vx, vy,
ω`` (its velocity in its body frame, from wheel odometry), ``f64 t, ax, ay,
gyro`` (the IMU sample, NaN when there is none; gyro NaN when the IMU has none).

**DRIVE** (sender the robot, term the robot's term, stamp the SENSOR time it
answers, seq a millisecond clock of that time, :func:`drive_seq`), payload
``u8 flags`` (bit 0: *leading*, drive me from the scenario's motion source;
bit 1: *calibrating*, hold me still), ``f64 v, ω``.

The world stops a robot whose agent has gone: when its presence token
disappears (a killed process's socket closes: milliseconds on loopback) or
when it has answered no SENSOR for ``drive_timeout`` seconds of simulated
time (a hung or cut-off agent). The world drives, as the leader, the robot
whose fresh DRIVE frames say *leading* (the highest term if several do).
"""

from __future__ import annotations

import argparse
import math
import signal
import struct
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from comms.wire import Frame, Kind

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
WORLD_SENDER = 0xFFFF
"""The sender id of the world's frames: not a robot (robot ids stay below it)."""

_SENSOR = struct.Struct(">Bd3d3d4d")
_DRIVE = struct.Struct(">Bdd")
IMU_SAMPLE, END_OF_RUN = 0x01, 0x02
LEADING, CALIBRATING = 0x01, 0x02


def presence_robot(key: str) -> int | None:
    """The robot whose presence token ``key`` is (``comms.keys.presence``), or ``None``.

    >>> presence_robot("swarm/demo/presence/4"), presence_robot("swarm/demo/presence/x")
    (4, None)
    """
    head, _, tail = key.rpartition("/")
    return int(tail) if head.endswith("/presence") and tail.isdigit() else None


@dataclass(frozen=True)
class Sensor:
    """What a robot's agent learns from the world in one tick.

    Attributes:
        t: the tick time, seconds.
        pose: ``(x, y, θ)`` from odometry.
        velocity: ``(vx, vy, ω)`` in the body frame.
        imu: ``(t, ax, ay, gyro)`` if the IMU sampled this tick.
        end: the end-of-run marker (the other fields mean nothing).
    """

    t: float
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    imu: tuple[float, float, float, float] | None = None
    end: bool = False


def sensor_frame(robot_seq: int, sensor: Sensor) -> Frame:
    """The SENSOR frame carrying ``sensor`` (``robot_seq``: the world's tick count).

    >>> s = Sensor(0.5, (1.0, 2.0, 0.1), (0.3, 0.0, 0.0), (0.5, 0.01, -0.02, math.nan))
    >>> back = read_sensor(sensor_frame(50, s))
    >>> back.pose, back.imu[:3]
    ((1.0, 2.0, 0.1), (0.5, 0.01, -0.02))
    """
    imu = sensor.imu if sensor.imu is not None else (math.nan,) * 4
    flags = (IMU_SAMPLE if sensor.imu is not None else 0) | (END_OF_RUN if sensor.end else 0)
    payload = _SENSOR.pack(flags, sensor.t, *sensor.pose, *sensor.velocity, *imu)
    return Frame(Kind.SENSOR, 0, WORLD_SENDER, robot_seq, sensor.t, payload)


def read_sensor(frame: Frame) -> Sensor:
    """The :class:`Sensor` of a SENSOR frame.

    Raises:
        ValueError: not a SENSOR frame, or a payload of the wrong size.
    """
    if frame.kind != Kind.SENSOR or len(frame.payload) != _SENSOR.size:
        raise ValueError(f"not a sensor frame: {frame.kind.name}, {len(frame.payload)} bytes")
    flags, t, *rest = _SENSOR.unpack(frame.payload)
    imu = tuple(rest[6:10]) if flags & IMU_SAMPLE else None
    return Sensor(t, tuple(rest[0:3]), tuple(rest[3:6]), imu, bool(flags & END_OF_RUN))


@dataclass(frozen=True)
class Drive:
    """What a robot's agent asks of its wheels, answering the sensor frame of time ``t``.

    Attributes:
        t: the time of the sensor frame it answers.
        v: forward speed, m/s.
        omega: turn rate, rad/s.
        leading: the robot leads: the world drives it from the motion source.
        calibrating: its IMU is calibrating: hold it still.
        term: the robot's leadership term.
    """

    t: float
    v: float = 0.0
    omega: float = 0.0
    leading: bool = False
    calibrating: bool = False
    term: int = 0


def drive_seq(last: int, t: float) -> int:
    """The next DRIVE sequence number: a millisecond clock of ``t``, and always above ``last``.

    A clock rather than a count, so that an agent restarted for the same robot
    sends frames the world's replay guard takes as newer.

    >>> drive_seq(0, 1.25), drive_seq(1250, 1.2501)
    (1250, 1251)
    """
    return max(last + 1, math.floor(1000.0 * t))


def drive_frame(robot: int, seq: int, drive: Drive) -> Frame:
    """The DRIVE frame of robot ``robot`` (``seq`` from :func:`drive_seq`).

    >>> read_drive(drive_frame(3, 1250, Drive(1.25, 0.4, -0.1, term=2)))
    Drive(t=1.25, v=0.4, omega=-0.1, leading=False, calibrating=False, term=2)
    """
    flags = (LEADING if drive.leading else 0) | (CALIBRATING if drive.calibrating else 0)
    return Frame(Kind.DRIVE, drive.term, robot, seq, drive.t, _DRIVE.pack(flags, drive.v, drive.omega))


def read_drive(frame: Frame) -> Drive:
    """The :class:`Drive` of a DRIVE frame.

    Raises:
        ValueError: not a DRIVE frame, a payload of the wrong size, or a non-finite twist.
    """
    if frame.kind != Kind.DRIVE or len(frame.payload) != _DRIVE.size:
        raise ValueError(f"not a drive frame: {frame.kind.name}, {len(frame.payload)} bytes")
    flags, v, omega = _DRIVE.unpack(frame.payload)
    if not (math.isfinite(v) and math.isfinite(omega)):
        raise ValueError("a drive frame with a non-finite twist")
    return Drive(frame.stamp, v, omega, bool(flags & LEADING), bool(flags & CALIBRATING), frame.term)


# -- the command line ----------------------------------------------------------------------------


def _interrupt_on_sigterm() -> None:
    """Make SIGTERM end a process the way Ctrl-C does: cleanly, outputs written."""

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


def cmd_world(args: argparse.Namespace) -> int:
    from swarm import scenario
    from swarm.worldproc import WorldOptions, WorldProcess

    sc = scenario.load(args.scenario, args.set)
    out = args.out or Path("out") / f"{sc.name}-world"
    options = WorldOptions(
        listen=args.listen,
        connect=args.connect,
        wait=args.wait,
        drive_timeout=args.drive_timeout,
        status_every=args.status_every,
    )
    _interrupt_on_sigterm()
    world = WorldProcess(sc, out, options, seed=args.seed, duration=args.duration)
    metrics = world.execute()
    rt = metrics["realtime"]
    print(
        f"{sc.name}: {metrics['status']} at t = {metrics['simulated_s']:.2f} s; behind real time "
        f"max {rt['behind_max_s']:.3f} s, at the end {rt['behind_final_s']:.3f} s; "
        f"collisions {metrics['collisions']}"
    )
    wrote = (
        ["metrics.json", "events.jsonl"] + ["trajectory.png"] * sc.output.plot + ["run.mcap"] * sc.output.log
    )
    print(f"wrote {', '.join(wrote)} in {out}")
    return 130 if metrics["status"] == "interrupted" else 0


def cmd_agent(args: argparse.Namespace) -> int:
    from swarm import scenario
    from swarm.agentproc import AgentOptions, AgentProcess

    sc = scenario.load(args.scenario, args.set)
    options = AgentOptions(connect=args.connect, wait=args.wait, silence=args.silence)
    _interrupt_on_sigterm()
    return AgentProcess(sc, args.robot, options).execute()


def add_process_commands(sub: argparse._SubParsersAction) -> None:
    """Add ``swarm world`` and ``swarm agent`` to the subcommands ``sub`` of the ``swarm`` parser."""
    overrides = {
        "action": "append",
        "default": [],
        "metavar": "KEY=VALUE",
        "help": "override a scenario key (repeatable); give the world and every agent the same ones",
    }
    p = sub.add_parser("world", help="run a scenario's physics in real time; robots' brains connect to it")
    p.add_argument("scenario", help="shipped scenario name or path to a TOML file")
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--listen",
        default=DEFAULT_ENDPOINT,
        metavar="ENDPOINT",
        help=f"be the hub, listening here (default {DEFAULT_ENDPOINT})",
    )
    where.add_argument(
        "--connect", metavar="ENDPOINT", help="connect to a Zenoh router here instead of being the hub"
    )
    p.add_argument("--out", type=Path, metavar="DIR", help="output folder (default: out/NAME-world)")
    p.add_argument("--duration", type=float, metavar="T", help="override the scenario's duration, seconds")
    p.add_argument("--seed", type=int, metavar="S", help="override the scenario's seed")
    p.add_argument("--set", **overrides)
    p.add_argument(
        "--wait", type=float, default=30.0, metavar="S", help="wait for every agent before the clock starts"
    )
    p.add_argument(
        "--drive-timeout",
        type=float,
        default=0.5,
        metavar="S",
        help="stop a robot whose agent has not answered for this long, simulated seconds (default 0.5)",
    )
    p.add_argument(
        "--status-every", type=float, default=5.0, metavar="S", help="a status line every S seconds (0: none)"
    )
    p.set_defaults(func=cmd_world)

    p = sub.add_parser("agent", help="run one robot's brain, connected to a `swarm world`")
    p.add_argument("scenario", help="the world's scenario (name or TOML path)")
    p.add_argument("--robot", type=int, required=True, help="the robot's id (0 .. robots - 1)")
    p.add_argument(
        "--connect",
        default=DEFAULT_ENDPOINT,
        metavar="ENDPOINT",
        help=f"the world's hub or a router (default {DEFAULT_ENDPOINT})",
    )
    p.add_argument("--set", **overrides)
    p.add_argument(
        "--wait", type=float, default=30.0, metavar="S", help="keep trying to reach the world this long"
    )
    p.add_argument(
        "--silence", type=float, default=5.0, metavar="S", help="exit after S seconds without a sensor frame"
    )
    p.set_defaults(func=cmd_agent)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m swarm.processes world|agent ...``: the two commands without the rest of ``swarm``."""
    from swarm.schema import ScenarioError

    parser = argparse.ArgumentParser(prog="swarm")
    add_process_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ScenarioError, ValueError, OSError) as exc:
        print(f"swarm {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
