"""The ``swarm`` command.

Every subcommand reports a bad input as one line on stderr and exits with
status 2 (a bad argument too: no usage block, just the line); a traceback means
a bug in the simulator, not in the user's file. Zenoh's errors are reported the
same way, without the Rust source paths in its messages.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from agents.eightstar import StarCodec
from agents.methods import DEFAULT_METHOD, METHODS, get_method
from agents.reconstruct import normalise_axes
from comms import checks
from swarm import __version__
from swarm.cli.errors import OneLineParser, dispatch, interrupt_on_sigterm
from swarm.cli.notices import say_when_compiling
from swarm.paper.csvio import InputError, read_accel_csv, write_columns
from swarm.sim import patterns


def _vector(text: str) -> tuple[float, float]:
    try:
        x, y = (float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected VX,VY in m/s, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"expected VX,VY as finite numbers in m/s, got {text!r}")
    return x, y


def counted(n: int, noun: str) -> str:
    """``n`` and ``noun``, plural unless ``n`` is 1 (English nouns that take an ``s``).

    >>> counted(1, "follower"), counted(0, "follower"), counted(5, "sample")
    ('1 follower', '0 followers', '5 samples')
    """
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def clipped(codec: StarCodec, accel: np.ndarray) -> tuple[int, float]:
    """How many samples exceed what ``codec`` carries (it clips them), and that limit in m/s².

    The noise-shaping encoder clips to its :attr:`~agents.eightstar.StarCodec.shaping_radius`,
    the plain one to full scale; float magnitudes carry anything.

    >>> clipped(StarCodec(), np.array([[1.0, 0.0], [100.0, 0.0]]))
    (1, 19.6133)
    """
    if codec.levels is None:
        return 0, math.inf
    limit = codec.shaping_radius if codec.feedback else codec.full_scale
    return int(np.count_nonzero(np.hypot(accel[:, 0], accel[:, 1]) > limit)), float(limit)


def cmd_reconstruct(args: argparse.Namespace) -> int:
    from swarm.scenario.spec import MAX_DIRECTIONS

    t, accel = read_accel_csv(args.input)
    if args.directions is not None and args.directions > MAX_DIRECTIONS:
        raise ValueError(
            f"--directions must be at most {MAX_DIRECTIONS} (MAX_DIRECTIONS), got {args.directions}"
        )
    method = get_method(args.method, directions=args.directions, bits=args.bits)
    if args.out is not None and Path(args.out).resolve() == Path(args.input).resolve():
        raise InputError(f"{args.input}: --out is the input file, which would be overwritten")
    over, limit = clipped(method.codec, normalise_axes(accel) if args.normalize_input else accel)
    if over:
        print(
            f"swarm reconstruct: warning: {over} of {counted(len(t), 'sample')} exceed the codec's "
            f"{limit:.4g} m/s² and were clipped to it",
            file=sys.stderr,
        )
    result = method.run(t, accel, v0=args.v0, normalize_input=args.normalize_input)
    columns = {"t": t, "x": result.path[:, 0], "y": result.path[:, 1]}
    if result.velocity is not None:
        columns |= {"vx": result.velocity[:, 0], "vy": result.velocity[:, 1]}
    columns |= {"symbol": result.symbols.direction, "magnitude": result.symbols.magnitude}
    if args.out is None:
        args.out = Path(args.input).with_suffix(f".{method.name}.csv")
    write_columns(args.out, columns)
    print(f"{args.out}: {counted(len(t), 'sample')} reconstructed with {method.name}")
    if args.plot is not None:
        from swarm.plots.figures import plot_path

        unit = "normalised" if result.normalised else "m"
        plot_path(result.path, args.plot, f"{Path(args.input).name}: {method.name}", unit)
        print(f"{args.plot}: plot")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from swarm.paper.reproduce import reproduce

    report = reproduce(args.out, scale=args.scale)
    print(report["table"])
    print(f"\nwrote {Path(args.out) / 'reproduce.json'} and figures in {args.out}")
    return 0


def cmd_pattern(args: argparse.Namespace) -> int:
    pattern = patterns.get(args.name, args.samples)
    out = args.out or Path(f"{pattern.name}.csv")
    write_columns(
        out,
        {
            "t": pattern.t,
            "ax": pattern.accel[:, 0],
            "ay": pattern.accel[:, 1],
            "x": pattern.position[:, 0],
            "y": pattern.position[:, 1],
            "vx": pattern.velocity[:, 0],
            "vy": pattern.velocity[:, 1],
        },
    )
    v0 = ",".join(f"{v:.6g}" for v in pattern.v0)
    print(
        f"{out}: {counted(len(pattern.t), 'sample')} of {pattern.name}; initial velocity {v0} m/s "
        f"(reconstruct with --v0={v0})"
    )
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    from swarm.scenario import spec as scenario

    for name, path in sorted(scenario.shipped().items()):
        print(f"{name:<18} {scenario.load(path).description}")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from swarm.scenario import spec as scenario

    sc = scenario.load(args.scenario, args.set)
    overrides = "".join(f" --set {assignment}" for assignment in args.set)
    print(f"# swarm show {args.scenario}{overrides}: {sc.source}, every key resolved (defaults included)")
    print(scenario.to_toml(sc), end="")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from swarm.run.runner import Run, execute
    from swarm.scenario import spec as scenario
    from swarm.scenario.spec import MAX_ROBOTS

    overrides = [*args.set, *([f"comms.transport={args.transport}"] if args.transport else [])]
    if args.duration is not None:
        checks.positive("--duration", args.duration)
    if args.robots is not None and not 1 <= args.robots <= MAX_ROBOTS:
        raise ValueError(f"--robots must be 1 .. {MAX_ROBOTS:,} (MAX_ROBOTS), got {args.robots:,}")
    if args.speed is not None and args.live is None:  # else taken for a pace the run ignores
        raise ValueError("--speed paces a run watched with --live; without it a run goes as fast as it can")
    sc = scenario.load(args.scenario, overrides)
    scenario.check_tracking(sc, args.duration)
    if args.robots is not None:
        from swarm.scenario.grow import grown

        sc = grown(sc, args.robots)
    out = args.out or Path("out") / sc.name
    gif = args.gif or sc.output.gif
    if args.mp4:  # refused before the run, not after minutes of it
        from swarm.plots.figures import mp4_encoder

        try:
            mp4_encoder()
        except ModuleNotFoundError as exc:
            raise ValueError(str(exc)) from None
    live = None
    if args.live is not None:
        from swarm.log.live import LiveView

        speed = 1.0 if args.speed is None else checks.positive("--speed", args.speed)
        live = LiveView(port=args.live, speed=speed)
        print(f"live view: open {live.url} in Foxglove (layout: docs/foxglove-layout.json)", file=sys.stderr)
    if not args.quiet:
        say_when_compiling()
    with interrupt_on_sigterm():  # a SIGTERM keeps the partial metrics, plot and log, as Ctrl-C does
        try:
            run = Run(sc, out, seed=args.seed, duration=args.duration)
        except KeyboardInterrupt:
            print("interrupted before the run started: nothing written", file=sys.stderr)
            return 130
        try:
            metrics = execute(run, progress=not args.quiet, gif=args.gif or None, live=live, mp4=args.mp4)
        except KeyboardInterrupt:
            print(f"interrupted: partial metrics, plot and log in {out}", file=sys.stderr)
            return 130
        finally:
            if live is not None:
                live.close()
    if "leadership" in metrics:
        lead = metrics["leadership"]
        moves = ", ".join(f"{h['t']:.1f} s {h['reason']} → robot {h['robot']}" for h in lead["handovers"])
        print(
            f"{sc.name}: formation error RMS {lead['formation']['rms_m']:.2f} m around the current leader; "
            f"handovers: {moves or 'none'}; collisions {metrics['collisions']}"
        )
    else:
        parts = ", ".join(
            f"{part} {metrics.get('summary', {}).get(f'{part}_rms_m', float('nan')):.3f}"
            for part in ("codec", "estimation", "tracking")
        )
        e2e = metrics.get("summary", {}).get("end_to_end_rms_m", float("nan"))
        print(
            f"{sc.name}: {counted(len(run.followers), 'follower')}, end-to-end RMS {e2e:.3f} m ({parts}); "
            f"collisions {metrics['collisions']}"
        )
    wrote = (
        ["events.jsonl"]
        + ["trajectory.png"] * sc.output.plot
        + ["run.gif"] * gif
        + ["run.mp4"] * args.mp4
        + ["run.mcap"] * sc.output.log
    )
    print(f"wrote {out}/metrics.json, {', '.join(wrote)}")
    return 0


def cmd_log_repair(args: argparse.Namespace) -> int:
    from mcap.exceptions import InvalidMagic

    from swarm.log.repair import repair_log

    out = args.out or args.log.with_suffix(".repaired.mcap")
    try:
        report = repair_log(args.log, out)
    except InvalidMagic:
        raise ValueError(f"{args.log}: not an MCAP file (nothing to repair)") from None
    print(
        f"{args.log}: {report.ended}; wrote {out}: {counted(report.messages, 'message')} on "
        f"{counted(report.channels, 'channel')}, with a summary and footer"
    )
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from swarm.log.replay import replay

    warnings: list[str] = []
    for path in replay(args.log, args.out, warnings, replace=args.replace):
        print(f"{path}")
    for warning in warnings:
        print(f"swarm replay: warning: {warning}", file=sys.stderr)
    return 0


def _add_set(p: argparse.ArgumentParser) -> None:
    """``--set KEY=VALUE``, repeatable: the scenario overrides ``swarm run`` and ``swarm show`` take."""
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario key, e.g. --set imu.preset=noiseless (repeatable; docs/scenario-keys.md)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``swarm`` command."""
    parser = OneLineParser(
        prog="swarm",
        description="2D multi-robot swarm simulator with rotating leadership and eight-star path sharing",
    )
    parser.add_argument("--version", action="version", version=f"swarm {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("reconstruct", help="reconstruct a path from an acceleration CSV (t,ax,ay)")
    p.add_argument("input", help="CSV with a header naming t (s), ax, ay (m/s²)")
    p.add_argument(
        "--method",
        choices=list(METHODS),
        default=DEFAULT_METHOD,
        help=f"reconstruction method (default: {DEFAULT_METHOD})",
    )
    p.add_argument("--out", type=Path, help="output CSV (default: INPUT.METHOD.csv)")
    p.add_argument("--plot", type=Path, help="write a PNG of the reconstruction")
    p.add_argument(
        "--v0",
        type=_vector,
        default=(0.0, 0.0),
        metavar="VX,VY",
        help="initial velocity in m/s (default: at rest)",
    )
    p.add_argument("--directions", type=int, help="star directions (default 8)")
    p.add_argument("--bits", type=int, help="magnitude bits (default 8)")
    p.add_argument(
        "--normalize-input",
        action="store_true",
        help="divide each input axis by its max first, as the paper's patterns were",
    )
    p.set_defaults(func=cmd_reconstruct)

    p = sub.add_parser("reproduce", help="redo the paper's Table 1 and Figs. 4-7, with our methods")
    p.add_argument("--out", type=Path, default=Path("out/reproduce"), help="output folder")
    p.add_argument(
        "--scale", type=float, default=1.0, help="fraction of the paper's sample counts (default 1)"
    )
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("pattern", help="write one of the paper's patterns as a CSV (t,ax,ay,x,y,...)")
    p.add_argument("name", choices=list(patterns.PATTERNS))
    p.add_argument("--samples", type=int, help="number of samples (default: the paper's)")
    p.add_argument("--out", type=Path, help="output CSV (default: NAME.csv)")
    p.set_defaults(func=cmd_pattern)

    p = sub.add_parser("scenarios", help="list the shipped scenarios")
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser("show", help="print a scenario as TOML with every key resolved (what a run uses)")
    p.add_argument("scenario", help="shipped scenario name (see `swarm scenarios`) or path to a TOML file")
    _add_set(p)
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("run", help="run a scenario (a shipped name or a TOML path)")
    p.add_argument("scenario", help="shipped scenario name (see `swarm scenarios`) or path to a TOML file")
    p.add_argument("--seed", type=int, help="override the scenario's seed")
    p.add_argument("--duration", type=float, help="override the scenario's duration, seconds")
    p.add_argument("--out", type=Path, help="output folder (default: out/NAME)")
    _add_set(p)
    p.add_argument(
        "--transport",
        choices=["zenoh", "local"],
        help="zenoh (one session per robot; the default of every scenario) or local (in-process)",
    )
    p.add_argument(
        "--robots",
        type=int,
        metavar="N",
        help="grow the swarm to N robots: the followers' kinds repeated in a grid behind the leader",
    )
    p.add_argument("--gif", action="store_true", help="also write an animated GIF")
    p.add_argument(
        "--mp4", action="store_true", help="also write the animation as MP4 (pip install '.[video]')"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    from swarm.log.live import DEFAULT_PORT  # the module imports the SDK only when a view starts

    p.add_argument(
        "--live",
        type=int,
        nargs="?",
        const=DEFAULT_PORT,
        metavar="PORT",
        help=f"serve the run live to Foxglove on ws://127.0.0.1:PORT (default {DEFAULT_PORT}; "
        "pip install '.[live]')",
    )
    p.add_argument(
        "--speed",
        type=float,
        help="with --live: simulated seconds per wall second while watched (default 1)",
    )
    p.set_defaults(func=cmd_run)

    p = sub.add_parser(
        "stress", help="randomised election runs under faults: safety violations, re-election times"
    )
    from swarm.experiments.stress import add_arguments, cmd_stress

    add_arguments(p)
    p.set_defaults(func=cmd_stress)

    p = sub.add_parser(
        "sweep", help="run a scenario over a grid of values × seeds, in parallel; a tidy table and plots"
    )
    from swarm.experiments.sweep import add_arguments as add_sweep_arguments
    from swarm.experiments.sweep import cmd_sweep

    add_sweep_arguments(p)
    p.set_defaults(func=cmd_sweep)

    from swarm.bench import add_bench_commands

    add_bench_commands(sub)

    from swarm.cli.procs import add_process_commands

    add_process_commands(sub)

    p = sub.add_parser("log", help="run logs: `swarm log repair RUN.mcap` makes a killed run's log whole")
    logs = p.add_subparsers(dest="log_command", required=True)
    q = logs.add_parser("repair", help="rewrite a log cut short by a kill so that every MCAP reader opens it")
    q.add_argument("log", type=Path, help="the run.mcap of a killed run")
    q.add_argument("--out", type=Path, help="the repaired file (default: LOG with .repaired.mcap)")
    q.set_defaults(func=cmd_log_repair)

    p = sub.add_parser("replay", help="redraw a run's plots from its MCAP log alone")
    p.add_argument("log", type=Path, help="run.mcap written by `swarm run`")
    p.add_argument("--out", type=Path, help="output folder (default: beside the log)")
    p.add_argument(
        "--replace",
        action="store_true",
        help="write trajectory.png (by default trajectory.replayed.png, keeping the run's own)",
    )
    p.set_defaults(func=cmd_replay)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``swarm`` console script."""
    return dispatch(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
