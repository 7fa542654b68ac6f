"""``swarm world`` and ``swarm agent``: a scenario's physics in one process, each robot's brain in another.

``python -m swarm.cli.procs world|agent ...`` runs the two commands without
building the rest of the ``swarm`` parser (an agent process starts sooner).
The frames between them are :mod:`swarm.procs.protocol`'s.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from swarm.cli.errors import interrupt_on_sigterm, report
from swarm.cli.notices import say_when_compiling
from swarm.procs.protocol import DEFAULT_ENDPOINT

LIVE_DEFAULT = object()
"""``--live`` without a port: the live view's own default (``swarm.log.live.DEFAULT_PORT``)."""


def cmd_world(args: argparse.Namespace) -> int:
    from comms import checks
    from swarm.procs.world import WorldOptions, WorldProcess
    from swarm.scenario import spec as scenario

    sc = scenario.load(args.scenario, args.set)
    out = args.out or Path("out") / f"{sc.name}-world"
    options = WorldOptions(
        listen=args.listen,
        connect=args.connect,
        wait=args.wait,
        drive_timeout=args.drive_timeout,
        status_every=args.status_every,
        speed=checks.positive("--speed", args.speed),
    )
    live = None
    if args.live is not None:  # as swarm run: a missing SDK is one line naming the `live` extra
        from swarm.log.live import LiveView

        port = {} if args.live is LIVE_DEFAULT else {"port": args.live}
        live = LiveView(**port, speed=args.speed)
        print(f"live view: open {live.url} in Foxglove (layout: docs/foxglove-layout.json)", file=sys.stderr)
    say_when_compiling()
    try:
        with interrupt_on_sigterm():
            world = WorldProcess(sc, out, options, seed=args.seed, duration=args.duration)
            metrics = world.execute(live=live)
    finally:
        if live is not None:
            live.close()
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
    if metrics["status"] == "interrupted":
        return 130
    if not any(agent["seen"] for agent in metrics["agents"].values()):
        alone = ValueError(
            f"no agent connected: waited {args.wait:g} s, then ran {metrics['simulated_s']:.2f} s alone "
            f"(start `swarm agent {args.scenario} --robot ID` for each robot, with the same --set)"
        )
        report("world", alone)
        return 1
    return 0


def cmd_agent(args: argparse.Namespace) -> int:
    from swarm.procs.agent import AgentOptions, AgentProcess
    from swarm.scenario import spec as scenario

    sc = scenario.load(args.scenario, args.set)
    options = AgentOptions(connect=args.connect, wait=args.wait, silence=args.silence)
    say_when_compiling()  # before its clock, as its kernels load
    with interrupt_on_sigterm():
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
    p.add_argument(  # its default port is LiveView's: importing swarm.log.live here would slow every agent
        "--live",
        type=int,
        nargs="?",
        const=LIVE_DEFAULT,
        metavar="PORT",
        help="serve the world live to Foxglove on ws://127.0.0.1:PORT (default: Foxglove's usual port, "
        "as `swarm run --live`; pip install '.[live]')",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="S",
        help="simulated seconds per wall second (default 1: real time); the agents must keep up",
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
    """``python -m swarm.cli.procs world|agent ...``: the two commands without the rest of ``swarm``."""
    from swarm.cli.errors import OneLineParser, dispatch

    parser = OneLineParser(prog="swarm")
    add_process_commands(parser.add_subparsers(dest="command", required=True))
    return dispatch(parser, argv)


if __name__ == "__main__":
    sys.exit(main())
