"""``swarm bench``: measured costs of the simulator, each beside the floor it cannot beat.

``swarm bench comms`` (:mod:`swarm.bench.comms_bench`) times eight-star symbols
between two processes over Zenoh against raw Zenoh puts on the same link;
``swarm bench sim`` (:mod:`swarm.bench.sim_bench`) times whole scenario steps
at growing swarm sizes against bare physics stepping the same bodies;
``swarm bench env`` (:mod:`swarm.bench.env_bench`) times the PettingZoo
environment against mpe2's ``simple_spread`` (and VMAS's, if installed) at the
same sizes; ``swarm bench startup`` (:mod:`swarm.bench.startup_bench`) times
``swarm run`` from launch to its first step, with a cold and a warm kernel cache.
Benchmarks are measured and printed, never asserted: these machines are
noisy, so compare the numbers of one run with each other, not across runs.

The submodules are imported when a subcommand runs, so that building the
``swarm`` parser stays cheap.
"""

from __future__ import annotations

import argparse


def add_bench_commands(sub: argparse._SubParsersAction) -> None:
    """Register ``bench comms``, ``sim``, ``env`` and ``startup`` on the ``swarm`` command's subparsers."""
    from swarm.bench import comms_bench, env_bench, sim_bench, startup_bench

    bench = sub.add_parser("bench", help="benchmarks: comms latency and throughput, simulation speed")
    kinds = bench.add_subparsers(dest="bench", required=True)
    p = kinds.add_parser("comms", help="symbol latency and throughput between two processes over Zenoh")
    comms_bench.add_arguments(p)
    p.set_defaults(func=comms_bench.cmd_comms)
    p = kinds.add_parser("sim", help="swarm-steps per second of a full scenario against bare physics")
    sim_bench.add_arguments(p)
    p.set_defaults(func=sim_bench.cmd_sim)
    p = kinds.add_parser("env", help="PettingZoo env steps per second against mpe2's simple_spread")
    env_bench.add_arguments(p)
    p.set_defaults(func=env_bench.cmd_env)
    p = kinds.add_parser(
        "startup", help="seconds from launching `swarm run` to its first step, cold and warm"
    )
    startup_bench.add_arguments(p)
    p.set_defaults(func=startup_bench.cmd_startup)
