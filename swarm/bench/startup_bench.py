"""``swarm bench startup``: how long ``swarm run`` takes from launch to its first step, cold and warm.

What a user waits for before anything moves: the interpreter, the imports,
reading the scenario, building the run (the world, the brains, the Zenoh
sessions of a scenario that uses Zenoh) and the first tick. Each launch is a
fresh process running exactly ``swarm run SCENARIO --quiet`` (the command's
own ``main``), into a temporary folder; the bench only wraps
:meth:`swarm.run.runner.Run.step` so that the process reports the moment its
first step returns, and then ends without running the rest. The parent's
clock and the child's are the same system-wide monotonic clock, so the time
includes starting the interpreter.

*Cold* is a first launch with an empty kernel cache (``NUMBA_CACHE_DIR``
pointing at a new folder: the compiled kernels, :mod:`swarm.sim.kernels`, are
compiled again); *warm* is a launch after one that filled that cache, which is
what every launch but the first after an install or an edit of the kernels
gets. Python's own bytecode is left as the environment has it. The figures
are medians over ``--runs`` launches of each.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from swarm.bench.report import table, write_json

CHILD = """
import os, sys, time

from swarm.run import runner

step, build = runner.Run.step, runner.Run.__init__

def built(self, *args, **kwargs):
    print("imported", IMPORTED, flush=True)
    build(self, *args, **kwargs)
    print("built", time.monotonic(), flush=True)

def first(self, *args, **kwargs):
    step(self, *args, **kwargs)
    print("stepped", time.monotonic(), flush=True)
    os._exit(0)  # the first step is what was timed: nothing else to wait for

runner.Run.__init__, runner.Run.step = built, first
from swarm.cli.main import main

IMPORTED = time.monotonic()
sys.exit(main(sys.argv[1:]))
"""
"""The launched process: ``swarm run``'s own ``main``, reporting when it has imported, built and stepped."""

MARKS = ("imported", "built", "stepped")


def launch(
    scenario: str, overrides: tuple[str, ...], kernel_cache: Path | None, timeout: float = 300.0
) -> dict[str, float]:
    """One ``swarm run SCENARIO`` from launch to its first step; seconds since launch at each mark.

    ``kernel_cache`` is numba's cache folder (``None``: its default, beside the kernels).
    """
    env = dict(os.environ)
    if kernel_cache is not None:
        env["NUMBA_CACHE_DIR"] = str(kernel_cache)
    with tempfile.TemporaryDirectory(prefix="swarm-startup-") as out:
        sets = [part for assignment in overrides for part in ("--set", assignment)]
        command = [sys.executable, "-c", CHILD, "run", scenario, "--quiet", "--out", out, *sets]
        began = time.monotonic()
        done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=timeout)
    marks = {}
    for line in done.stdout.splitlines():
        name, _, value = line.partition(" ")
        if name in MARKS:
            marks[name] = float(value) - began
    if "stepped" not in marks:
        raise RuntimeError(f"swarm run {scenario} ended before its first step:\n{done.stderr[-2000:]}")
    return marks


def bench_startup(scenario: str = "experiment1", overrides: tuple[str, ...] = (), runs: int = 3) -> dict:
    """``runs`` cold launches (each with a new, empty kernel cache) and ``runs`` warm ones (a filled one)."""
    if runs < 1:
        raise ValueError(f"runs must be at least 1, got {runs}")
    with tempfile.TemporaryDirectory(prefix="swarm-kernels-") as caches:
        cold = [launch(scenario, overrides, Path(caches) / f"cold{k}") for k in range(runs)]
        warm_cache = Path(caches) / "cold0"  # filled by the first cold launch
        warm = [launch(scenario, overrides, warm_cache) for _ in range(runs)]

    def medians(launches: list[dict]) -> dict:
        return {mark: statistics.median(marks[mark] for marks in launches) for mark in MARKS}

    return {
        "scenario": scenario,
        "overrides": list(overrides),
        "runs": runs,
        "python": sys.version.split()[0],
        "cold": medians(cold),
        "warm": medians(warm),
        "launches": {"cold": cold, "warm": warm},
    }


def format_startup(result: dict) -> str:
    """The table ``swarm bench startup`` prints."""
    rows = []
    for cache in ("cold", "warm"):
        m = result[cache]
        imports, build, first = m["imported"], m["built"] - m["imported"], m["stepped"] - m["built"]
        rows.append([cache, f"{imports:.2f}", f"{build:.2f}", f"{first:.2f}", f"{m['stepped']:.2f}"])
    overrides = "".join(f" --set {o}" for o in result["overrides"])
    return "\n".join(
        [
            f"swarm bench startup: `swarm run {result['scenario']}{overrides}` from launch to its first "
            f"step, median of {result['runs']} launches each (Python {result['python']})",
            "cold: an empty kernel cache (the kernels compile); warm: the cache a launch filled",
            "",
            table(["kernels", "interpreter + imports s", "build s", "first step s", "to first step s"], rows),
        ]
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``swarm bench startup``."""
    parser.add_argument(
        "--scenario", default="experiment1", help="the shipped scenario (or TOML) run (default experiment1)"
    )
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a key of the scenario"
    )
    parser.add_argument("--runs", type=int, default=3, help="launches of each kind (default 3)")
    parser.add_argument("--json", type=Path, help="also write the results to this JSON file")


def cmd_startup(args: argparse.Namespace) -> int:
    """Run ``swarm bench startup`` as ``args`` say, print the table, write the JSON if asked."""
    result = bench_startup(args.scenario, tuple(args.set), args.runs)
    print(format_startup(result))
    if args.json is not None:
        print(f"wrote {write_json(args.json, result)}")
    return 0
