"""``swarm bench sim``: whole scenario steps at N robots, beside bare physics stepping the same bodies.

The scenario is a shipped one (``wedge`` by default) grown to N robots
(:func:`swarm.scenario.grow.grown`): its
leader, and its followers' kinds repeated in turn to fill a square grid
behind the leader at the formation's spacing (a ``custom`` formation), in an
arena enlarged to hold it; obstacles the grid would cover are dropped. All
the rest is the file's: IMU noise and gyro, codec, estimator, reconstruction,
pursuit, the leader's motion. Only what a benchmark must not pay for is
switched off: the transport is the in-process bus (``comms.transport =
local``), leadership is off (``--leadership`` turns it on: every robot
runs its election, heartbeats and all, and then has a brain of its own), no
log, no plot.

Two runs of it are built. The first is ticked as ``swarm run`` ticks it, by
the same :class:`swarm.run.runner.Recorder` (:meth:`swarm.run.runner.Run.step`:
brains, IMUs, bus, drive model, physics; then the tick's events written to
``events.jsonl``, its collisions drained), with log and plot off, so the bench
and a run agree; the second only its pymunk world,
its control bodies given the very twists the first one's drives delivered in
that tick, so it holds the same bodies in the same state (pymunk is
deterministic; the result says whether they stayed equal): the *floor*,
:meth:`swarm.sim.world.World.advance`, which is one bulk velocity write, the
substeps and one bulk state read: bare pymunk on these bodies. They alternate tick by
tick, so the machine's noise falls on both alike. Timing starts after a
warm-up that covers the leader's calibration at rest, so the followers are
tracking. With ``--profile`` a further stretch of ticks runs under cProfile.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import pstats
import tempfile
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from swarm.bench.report import sizes_type, table, write_json

if TYPE_CHECKING:
    from swarm.run.runner import Recorder
    from swarm.scenario.spec import Scenario

DEFAULT_SIZES = (10, 100)
EXTRA_S = 0.5
"""Seconds of simulated motion after the leader's warm-up that the warm-up also covers."""


def scaled_scenario(base: Scenario, n: int, leadership: bool = False) -> Scenario:
    """``base`` grown to ``n`` robots (:func:`swarm.scenario.grow.grown`), on the bench's terms.

    The bench's terms: the in-process bus, no log, no plot, and leadership off
    unless ``leadership`` (then elections run as the base's leadership table says).
    """
    from swarm.scenario.grow import grown

    sc = grown(base, n)
    return replace(
        sc,
        description=f"{sc.description} (swarm bench sim)",
        comms=replace(sc.comms, transport="local"),
        leadership=replace(sc.leadership, enabled=leadership),
        output=replace(sc.output, log=False, plot=False, gif=False),
    )


def bench_size(
    scenario: Scenario,
    steps: int,
    warmup: int | None,
    profile: int = 0,
    sort: str = "cumulative",
    host_followers: bool = True,
) -> dict:
    """Time ``steps`` ticks of the full scenario and of its bare world; optionally profile ``profile`` more.

    Args:
        scenario: the scenario, already scaled (see :func:`scaled_scenario`).
        steps: ticks timed.
        warmup: ticks run first, untimed; ``None``: the leader's warm-up plus ``EXTRA_S``.
        profile: ticks of :meth:`Run.step` run under cProfile after the timing (0: none).
        sort: the profile's order, ``cumulative`` or ``tottime``.
        host_followers: as :class:`swarm.run.runner.Run` takes it; ``False`` gives
            every robot its own brain and bus (over Zenoh: its own session).
    """
    from swarm.run.runner import Recorder, Run  # the runner pulls in scipy: only when benchmarking

    dt = scenario.world.dt
    if warmup is None:
        warmup = math.ceil((scenario.leader.warmup + EXTRA_S) / dt)
    total = (warmup + steps + profile) * dt
    scenario = replace(scenario, duration=max(scenario.duration, total))
    began = time.perf_counter()
    out = tempfile.TemporaryDirectory(prefix="swarm-bench-")
    run = Run(scenario, Path(out.name), host_followers=host_followers)
    bare = Run(replace(scenario, comms=replace(scenario.comms, transport="local")), Path(out.name))
    bare.close()  # only its world is used
    floor = bare.world
    built = time.perf_counter() - began
    events = open(Path(out.name) / "events.jsonl", "w")  # noqa: SIM115 (closed in the finally below)
    recorder = Recorder(run, events)  # what `swarm run` does with a tick, log and plot off
    ticks = iter(range(warmup + steps + profile))

    def tick() -> tuple[int, int]:
        a = time.perf_counter_ns()
        recorder.tick(next(ticks))
        b = time.perf_counter_ns()
        twist = run.world.drive_twist  # made on request: not the floor's to pay
        c = time.perf_counter_ns()
        floor.advance(twist[:, 0], twist[:, 1])
        d = time.perf_counter_ns()
        floor.drain_collisions()  # the floor's are only forgotten
        return b - a, d - c

    try:
        for _ in range(warmup):
            tick()
        full_ns = floor_ns = 0
        for _ in range(steps):
            a, b = tick()
            full_ns += a
            floor_ns += b
        lockstep = bool(np.array_equal(run.world.pose, floor.pose))
        top = _profile(recorder, ticks, profile, sort) if profile else None
        followers = len(run.followers)
        collisions = dict(run.world.collision_counts)
    finally:
        run.close()
        events.close()
        out.cleanup()
    n = run.n
    full_s, floor_s = full_ns * 1e-9, floor_ns * 1e-9
    result = {
        "n": n,
        "transport": scenario.comms.transport,
        "sessions": len(run.agents) + (run.flock is not None),
        "hosted": run.flock is not None,
        "followers": followers,
        "steps": steps,
        "warmup": warmup,
        "build_s": built,
        "full": {"steps_per_s": steps / full_s, "us_per_robot_step": full_s / (steps * n) * 1e6},
        "floor": {"steps_per_s": steps / floor_s, "us_per_robot_step": floor_s / (steps * n) * 1e6},
        "gap": full_s / floor_s,
        "brains_us_per_robot_step": (full_s - floor_s) / (steps * n) * 1e6,
        "realtime_factor": steps * dt / full_s,
        "floor_in_lockstep": lockstep,
        "collisions": collisions,
        "obstacles": len(scenario.world.obstacles),
        "arena": list(scenario.world.arena),
    }
    if top is not None:
        result["profile"] = top
    return result


def _profile(recorder: Recorder, ticks: Iterator[int], steps: int, sort: str) -> dict:
    """Run ``steps`` more ticks (numbered by ``ticks``) under cProfile; the top ten functions, per tick."""
    profiler = cProfile.Profile()
    profiler.enable()
    for _ in range(steps):
        recorder.tick(next(ticks))
    profiler.disable()
    stats = pstats.Stats(
        profiler
    ).stats  # {(file, line, name): (primitive calls, calls, tottime, cumtime, callers)}
    column = 3 if sort == "cumulative" else 2
    total = max(entry[3] for entry in stats.values())  # the outermost frame: the whole stretch
    rows = []
    for (file, line, name), entry in sorted(stats.items(), key=lambda item: -item[1][column])[:10]:
        rows.append(
            {
                "function": _where(file, line, name),
                "calls_per_step": entry[1] / steps,
                "tottime_ms_per_step": entry[2] / steps * 1e3,
                "cumtime_ms_per_step": entry[3] / steps * 1e3,
                "cumtime_share": entry[3] / total,
            }
        )
    return {"steps": steps, "sort": sort, "top": rows}


def _where(file: str, line: int, name: str) -> str:
    """A function as ``package/module.py:line(name)``, or ``{built-in}`` for C functions."""
    if file == "~":
        return name
    parts = Path(file).parts
    for root in ("agents", "comms", "swarm", "pymunk", "numpy"):
        if root in parts:
            file = "/".join(parts[len(parts) - parts[::-1].index(root) - 1 :])
            break
    else:
        file = Path(file).name
    return f"{file}:{line}({name})"


def bench_sim(
    sizes: tuple[int, ...] = DEFAULT_SIZES,
    base: str = "wedge",
    overrides: tuple[str, ...] = (),
    steps: int = 300,
    warmup: int | None = None,
    profile: int = 0,
    sort: str = "cumulative",
    zenoh_sizes: tuple[int, ...] = (),
    leadership: bool = False,
    with_elections: bool = False,
) -> dict:
    """Every size of ``sizes`` timed, then ``zenoh_sizes`` over Zenoh.

    With ``with_elections`` every size is timed a second time with the elections on.
    """
    from swarm.scenario import spec as scenario

    if steps < 1:
        raise ValueError(f"steps must be at least 1, got {steps}")
    if warmup is not None and warmup < 0:
        raise ValueError(f"warmup must be >= 0, got {warmup}")
    loaded = scenario.load(base, list(overrides))
    results = [
        bench_size(scaled_scenario(loaded, n, leadership), steps, warmup, profile, sort) for n in sizes
    ]
    elections = [bench_size(scaled_scenario(loaded, n, True), steps, warmup) for n in sizes if with_elections]
    # Over Zenoh, one session per robot, then the followers hosted on one (a star round a hub: a mesh
    # of many peers in one process is the topology not to use, see the README).
    zenoh = [
        bench_size(
            replace(
                star := scaled_scenario(loaded, n, leadership),
                comms=replace(star.comms, transport="zenoh", zenoh={**star.comms.zenoh, "mode": "client"}),
            ),
            steps,
            warmup,
            host_followers=hosted,
        )
        for n in zenoh_sizes
        for hosted in (False, True)
    ]
    world = loaded.world
    return {
        "zenoh": zenoh,
        "elections": elections,
        "base": loaded.name,
        "leadership": leadership,
        "overrides": list(overrides),
        "dt": world.dt,
        "substeps": world.substeps,
        "spacing": loaded.formation.spacing,
        "sizes": results,
    }


def _size_table(sizes: list[dict]) -> str:
    """One row per size: the full tick, the floor, and what lies between."""
    rows = [
        [
            f"{r['n']:,}",
            f"{r['full']['steps_per_s']:,.0f}",
            f"{r['full']['us_per_robot_step']:,.1f}",
            f"{r['floor']['steps_per_s']:,.0f}",
            f"{r['floor']['us_per_robot_step']:,.2f}",
            f"{r['gap']:,.1f}×",
            f"{r['brains_us_per_robot_step']:,.1f}",
            f"{r['realtime_factor']:,.1f}×",
        ]
        for r in sizes
    ]
    headers = [
        "N",
        "steps/s",
        "µs/robot-step",
        "floor steps/s",
        "floor µs/robot-step",
        "gap",
        "brains µs/robot-step",
        "real time",
    ]
    return table(headers, rows)


def format_sim(result: dict) -> str:
    """The table (and, if profiled, the profiles) ``swarm bench sim`` prints."""
    first = result["sizes"][0]
    lines = [
        f"swarm bench sim: {result['base']} grown to N robots (grid at {result['spacing']:g} m), "
        "IMU + codec + reconstruction + tracking over the in-process bus, "
        + ("elections on" if result["leadership"] else "leadership off"),
        f"{first['steps']} ticks timed after {first['warmup']} warm-up ticks (dt {result['dt']:g} s, "
        f"{result['substeps']} substeps); floor: bare pymunk (World.advance) on the same bodies "
        "at the same twists",
        "",
        _size_table(result["sizes"]),
    ]
    if result.get("elections"):
        lines += ["", "the same with every robot's election running:", _size_table(result["elections"])]
    local = {r["n"]: r for r in result["sizes"]}
    if result.get("zenoh"):
        lines += [
            "",
            "over Zenoh on loopback (clients of one hub): a session per robot, or the leader's and "
            "one for the hosted followers:",
            table(
                ["N", "sessions", "steps/s", "µs/robot-step", "in-process, hosted, is"],
                [
                    [
                        f"{r['n']:,}",
                        f"{r['sessions']:,}",
                        f"{r['full']['steps_per_s']:,.0f}",
                        f"{r['full']['us_per_robot_step']:,.1f}",
                        f"{local[r['n']]['full']['steps_per_s'] / r['full']['steps_per_s']:,.1f}× faster"
                        if r["n"] in local
                        else "",
                    ]
                    for r in result["zenoh"]
                ],
            ),
        ]
    if not all(r["floor_in_lockstep"] for r in result["sizes"]):
        lines.append("note: a floor world drifted from the full run's (same commands, different state)")
    for r in result["sizes"]:
        if "profile" not in r:
            continue
        prof = r["profile"]
        lines += [
            "",
            f"profile at N={r['n']:,}: {prof['steps']} ticks under cProfile, top 10 by {prof['sort']}, "
            "per tick (cProfile inflates Python calls against C code)",
            table(
                ["function", "calls", "own ms", "cum ms", "cum %"],
                [
                    [
                        row["function"],
                        f"{row['calls_per_step']:,.1f}",
                        f"{row['tottime_ms_per_step']:,.3f}",
                        f"{row['cumtime_ms_per_step']:,.3f}",
                        f"{100 * row['cumtime_share']:.0f}",
                    ]
                    for row in prof["top"]
                ],
            ),
        ]
    return "\n".join(lines)


_sizes = sizes_type(1, "10,100,1000")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``swarm bench sim``."""
    parser.add_argument(
        "--sizes", type=_sizes, default=DEFAULT_SIZES, metavar="N,N,...", help="swarm sizes (default 10,100)"
    )
    parser.add_argument(
        "--scenario", default="wedge", help="the shipped scenario (or TOML) grown (default wedge)"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a key of the scenario before it is grown (robots, formation, arena, obstacles, "
        "transport, leadership and output are the bench's)",
    )
    parser.add_argument(
        "--zenoh-sizes",
        type=_sizes,
        default=(),
        metavar="N,N,...",
        help="also time these sizes over Zenoh, one session per robot (default none)",
    )
    parser.add_argument(
        "--leadership", action="store_true", help="run the elections too (every robot then has its own brain)"
    )
    parser.add_argument(
        "--with-elections",
        action="store_true",
        help="also time every size with the elections running (a second table, a third line in the plot)",
    )
    parser.add_argument("--steps", type=int, default=300, help="ticks timed per size (default 300)")
    parser.add_argument(
        "--warmup", type=int, help="ticks run first, untimed (default: the leader's warm-up + 0.5 s)"
    )
    parser.add_argument(
        "--profile", action="store_true", help="profile each size with cProfile, print the top 10"
    )
    parser.add_argument(
        "--profile-steps", type=int, default=100, help="ticks profiled per size (default 100)"
    )
    parser.add_argument(
        "--sort", choices=("cumulative", "tottime"), default="cumulative", help="the profile's order"
    )
    parser.add_argument("--json", type=Path, help="also write the results to this JSON file")
    parser.add_argument("--plot", type=Path, help="also draw cost per step against N into this PNG")


def cmd_sim(args: argparse.Namespace) -> int:
    """Run ``swarm bench sim`` as ``args`` say, print the table, write the JSON if asked."""
    result = bench_sim(
        args.sizes,
        args.scenario,
        tuple(args.set),
        args.steps,
        args.warmup,
        args.profile_steps if args.profile else 0,
        args.sort,
        args.zenoh_sizes,
        args.leadership,
        args.with_elections,
    )
    print(format_sim(result))
    if args.json is not None:
        print(f"wrote {write_json(args.json, result)}")
    if args.plot is not None:
        from swarm.plots.figures import plot_growth

        title = f"{result['base']} grown to N robots, dt {result['dt']:g} s, {result['substeps']} substeps"
        plot_growth(args.plot, result["sizes"], title, result["elections"])
        print(f"wrote {args.plot}")
    return 0
