"""``swarm bench env``: environment steps per second at N robots, beside MPE's ``simple_spread`` at N.

Both run in this process, in turns of about a tenth of a second each, so the
machine's noise falls on both alike: ours, :func:`swarm.env.parallel_env` of a
shipped scenario (``wedge`` by default) grown to N robots, with every
follower driven by random actions; and mpe2's ``simple_spread`` parallel env
with ``N`` agents and continuous random actions, in the newest version the
installed mpe2 ships (:func:`simple_spread_module`; the table's header says
which was timed). mpe2 1.2 renamed it ``simple_spread_v4``. What v4 changed
does not touch the comparison: the physics (``_mpe_utils/core.py``: ``dt``
0.1 s, damping 0.25) is the same file, and with the default full
observability the observation is the same size; v4 adds an optional
observation radius, routes the full observation through its slot selection,
and on the last allowed cycle reports success as termination (never reached
here, with ``max_cycles=10**9``). The actions are sampled
from each env's own action spaces before the clock starts (sampling a
gymnasium ``Box`` costs more than a small env's step, and it is the same for
any env), and terminations are off on our side, so neither env resets inside
the timing. The headline compares equal simulated time: MPE's step is its
``dt`` (0.1 s), so ours holds each action for as many 10 ms ticks (10,
``--ticks`` to choose another number). Ours at one tick a step is timed beside
them too, as the simulator's own rate; its ratio to MPE compares unlike steps
and is there for reference only.

Ours is also split into :meth:`swarm.run.runner.Run.step` (the simulator: brains,
IMUs, bus, physics) and the environment's own code (actions in, observations,
rewards and dicts out), to show where the time goes. mpe2 is not a dependency
of the package: ``pip install '.[bench]'``.

If VMAS is installed (``pip install '.[vmas]'``: it brings torch, which is
large, so it is an extra of its own and not in the test extra), its
``simple_spread`` with N agents is timed beside them as well, on the CPU with
torch on one thread, continuous actions drawn beforehand, in batches of
``--vmas-envs`` copies stepped together (VMAS's own way to be fast): its rate
is in env-steps per second (batches × copies), and its ratio to ours is at
equal simulated time too (its ``dt`` is read from its world, 0.1 s). Without
VMAS the bench says so in one line and leaves it out.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import re
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from swarm.bench.report import sizes_type, table, write_json
from swarm.scenario.spec import MAX_STEPS

DEFAULT_SIZES = (3, 10, 30, 100)
DEFAULT_VMAS_ENVS = (1, 256)
TURN_S = 0.1
"""Seconds of stepping per turn, before the other env's turn."""


def newest_simple_spread(names: Iterable[str]) -> str:
    """The newest ``simple_spread_vN`` among module ``names`` (mpe2 1.1 ships v3, 1.2 v4).

    >>> newest_simple_spread(["simple_v3", "simple_spread_v3", "simple_spread_v10", "simple_spread_v4"])
    'simple_spread_v10'
    """
    versions = {int(m.group(1)): name for name in names if (m := re.fullmatch(r"simple_spread_v(\d+)", name))}
    if not versions:
        raise SystemExit("swarm bench env: the installed mpe2 has no simple_spread_vN module")
    return versions[max(versions)]


def simple_spread_module() -> Any:
    """mpe2's newest ``simple_spread`` module; the extra's name if mpe2 is missing."""
    try:
        import mpe2
    except ImportError:
        raise SystemExit("swarm bench env needs mpe2: pip install '.[bench]'") from None
    name = newest_simple_spread(m.name for m in pkgutil.iter_modules(mpe2.__path__))
    return importlib.import_module(f"mpe2.{name}")


class _Timed:
    """An env stepped through a fixed cycle of pre-drawn ``actions``, with the time it took.

    Its ``steps`` count env-steps: ``copies`` of them a call of ``step`` (a batch of VMAS's or of
    SuperSuit's is that many envs stepped together), so that :attr:`rate` compares with one env
    of ours or MPE's stepped alone.
    """

    def __init__(self, env: Any, actions: list[Any], copies: int = 1) -> None:
        self.env, self.actions, self.copies = env, actions, copies
        self.steps = 0
        self.ns = 0

    def turn(self, seconds: float) -> None:
        """Step for about ``seconds`` (at least once)."""
        end = time.perf_counter_ns() + int(seconds * 1e9)
        k = 0
        while True:
            began = time.perf_counter_ns()
            self.env.step(self.actions[k % len(self.actions)])
            now = time.perf_counter_ns()
            self.ns += now - began
            self.steps += self.copies
            k += 1
            if now >= end:
                return

    @property
    def rate(self) -> float:
        return self.steps / (self.ns * 1e-9)

    def close(self) -> None:
        self.env.close()


def _timed_parallel(env: Any, pool: int, seed: int) -> _Timed:
    """A PettingZoo parallel env (ours or MPE's), reset and seeded, with ``pool`` action dicts
    sampled from its own action spaces."""
    env.reset(seed=seed)
    for k, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(seed + k)
    return _Timed(env, [{a: env.action_space(a).sample() for a in env.agents} for _ in range(pool)])


def vmas_module() -> Any | None:
    """VMAS if it is installed (the ``vmas`` extra), else ``None``: the bench then leaves it out."""
    try:
        import vmas
    except ImportError:
        return None
    return vmas


class _TimedVmas(_Timed):
    """VMAS's ``simple_spread``, ``envs`` copies stepped together through pre-drawn random actions."""

    def __init__(self, vmas: Any, n: int, envs: int, pool: int, seed: int) -> None:
        import torch

        torch.set_num_threads(1)  # as ours and MPE's: one core
        env = vmas.make_env(
            "simple_spread", num_envs=envs, device="cpu", continuous_actions=True, n_agents=n, seed=seed
        )
        env.reset()
        super().__init__(env, [[env.get_random_action(a) for a in env.agents] for _ in range(pool)], envs)
        self.envs = envs
        self.dt = float(env.world.dt)


class _TimedBatch(_Timed):
    """``copies`` of ours stepped together in a vector env, over ``workers`` processes.

    ``via`` ``supersuit``: the way RL libraries batch a PettingZoo env (``pettingzoo_env_to_vec_env_v1``
    then ``concat_vec_envs_v1``: every agent of every copy one row, the copies split between worker
    processes); ``swarm``: ours, the same rows and numbers (:mod:`swarm.env.vector_env`). Both
    cores step copies, as VMAS's batch does.
    """

    def __init__(
        self,
        scenario: str,
        n: int,
        ticks: int,
        physics: str,
        copies: int,
        workers: int,
        pool: int,
        seed: int,
        via: str,
    ) -> None:
        if via == "supersuit":
            try:
                import supersuit
            except ImportError:
                raise SystemExit("swarm bench env --batch needs SuperSuit: pip install '.[bench]'") from None
            one = supersuit.pettingzoo_env_to_vec_env_v1(_ours(scenario, n, ticks, physics))
            env = supersuit.concat_vec_envs_v1(one, copies, num_cpus=workers, base_class="gymnasium")
        else:
            from swarm.env.vector_env import vector_env

            env = vector_env(scenario, copies, workers, **_options(n, ticks, physics))
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        rows = env.num_envs  # agents × copies
        super().__init__(
            env, [rng.uniform(-1.0, 1.0, (rows, 2)).astype(np.float32) for _ in range(pool)], copies
        )
        self.workers, self.via = workers, via


def _options(n: int, ticks: int, physics: str = "scenario") -> dict[str, Any]:
    """The environment's options the bench times it with."""
    return {
        "robots": n,
        "ticks": ticks,
        "physics": physics,
        "max_cycles": MAX_STEPS // (2 * ticks),  # never reached: no reset inside the timing
        "collision_limit": None,
        "lost_distance": None,
    }


def _ours(scenario: str, n: int, ticks: int, physics: str = "scenario") -> Any:
    from swarm.env import parallel_env

    return parallel_env(scenario, **_options(n, ticks, physics))


def bench_size(
    n: int,
    scenario: str,
    seconds: float,
    ticks: int | None = None,
    seed: int = 0,
    vmas_envs: tuple[int, ...] = (),
    physics: str = "scenario",
    batch: tuple[int, ...] = (),
) -> dict:
    """Time our env and mpe2's ``simple_spread`` at ``n`` robots/agents for about ``seconds`` each.

    Three envs in alternating turns: ours holding each action for ``ticks``
    ticks (by default as many as make MPE's ``dt``: equal simulated time per
    step, the headline), ours at one tick a step (the simulator's own rate) and
    MPE; and, if VMAS is installed, its ``simple_spread`` in batches of each
    of ``vmas_envs`` copies. ``physics`` is the env option (``fast``: 0.1 s
    ticks); ``batch``: ours also as that many copies in SuperSuit's vector env,
    spread over every core (:class:`_TimedBatch`).
    """
    vmas = vmas_module() if vmas_envs else None
    simple_spread = simple_spread_module()
    mpe_env = simple_spread.parallel_env(N=n, max_cycles=10**9, continuous_actions=True)
    mpe_dt = float(mpe_env.unwrapped.world.dt)
    probe = _ours(scenario, n, 1, physics)
    dt = probe.scenario.world.dt
    probe.close()
    ticks = ticks if ticks is not None else max(1, round(mpe_dt / dt))
    ours_env, tick_env = _ours(scenario, n, ticks, physics), _ours(scenario, n, 1, physics)
    ours_batches: list[_TimedBatch] = []
    try:
        ours, per_tick, mpe = (
            _timed_parallel(ours_env, 16, seed),
            _timed_parallel(tick_env, 16, seed),
            _timed_parallel(mpe_env, 16, seed),
        )
        batches = [] if vmas is None else [_TimedVmas(vmas, n, envs, 16, seed) for envs in vmas_envs]
        workers = os.cpu_count() or 1
        for copies in batch:
            for via in ("supersuit", "swarm"):
                ours_batches.append(
                    _TimedBatch(scenario, n, ticks, physics, copies, min(workers, copies), 16, seed, via)
                )
        run = ours_env.run
        inner = run.step
        sim_ns = [0]

        def timed_step(drive: Any = None) -> None:
            began = time.perf_counter_ns()
            inner(drive)
            sim_ns[0] += time.perf_counter_ns() - began

        run.step = timed_step  # this run only: the bench's own clock round the simulator
        timed_all = (ours, per_tick, mpe, *batches, *ours_batches)
        while min(timed.ns for timed in timed_all) < seconds * 1e9:
            for timed in timed_all:
                timed.turn(TURN_S)
        agents = len(ours_env.possible_agents)
    finally:
        ours_env.close()
        tick_env.close()
        mpe_env.close()
        for timed in ours_batches:
            timed.close()
    step_us = ours.ns / ours.steps * 1e-3
    sim_us = sim_ns[0] / ours.steps * 1e-3
    vmas_rows = [
        {
            "envs": b.envs,
            "dt": b.dt,
            "env_steps": b.steps,
            "env_steps_per_s": b.rate,
            "ratio": ours.rate * ticks * dt / (b.rate * b.dt),
        }
        for b in batches
    ]
    batch_rows = [
        {
            "via": b.via,
            "copies": b.copies,
            "workers": b.workers,
            "env_steps": b.steps,
            "env_steps_per_s": b.rate,
            "ratio_mpe": b.rate * ticks * dt / (mpe.rate * mpe_dt),
            "ratio_vmas": {
                v["envs"]: b.rate * ticks * dt / (v["env_steps_per_s"] * v["dt"]) for v in vmas_rows
            },
        }
        for b in ours_batches
    ]
    return {
        "n": n,
        "agents": agents,
        "physics": physics,
        "dt": dt,
        "ticks": ticks,
        "step_s": {"ours": ticks * dt, "mpe": mpe_dt},
        "ours": {"steps": ours.steps, "steps_per_s": ours.rate},
        "ours_per_tick": {"steps": per_tick.steps, "steps_per_s": per_tick.rate},
        "mpe": {"steps": mpe.steps, "steps_per_s": mpe.rate},
        "ratio": ours.rate * ticks * dt / (mpe.rate * mpe_dt),
        "ratio_per_tick": per_tick.rate / mpe.rate,
        "step_us": step_us,
        "run_step_us": sim_us,
        "env_us": step_us - sim_us,
        "env_share": (step_us - sim_us) / step_us,
        "vmas": vmas_rows,
        "batched": batch_rows,
    }


def bench_env(
    sizes: tuple[int, ...] = DEFAULT_SIZES,
    scenario: str = "wedge",
    seconds: float = 2.0,
    ticks: int | None = None,
    vmas_envs: tuple[int, ...] = DEFAULT_VMAS_ENVS,
    physics: str = "scenario",
    batch: tuple[int, ...] = (),
) -> dict:
    """Every size of ``sizes`` timed (see :func:`bench_size`); VMAS in ``vmas_envs`` batches if installed."""
    if not seconds > 0:
        raise ValueError(f"seconds must be positive, got {seconds}")
    if ticks is not None and ticks < 1:
        raise ValueError(f"ticks must be at least 1, got {ticks}")
    from importlib.metadata import version

    mpe = simple_spread_module()  # fails early, naming the extra, if mpe2 is missing
    vmas = vmas_module() if vmas_envs else None
    return {
        "scenario": scenario,
        "mpe": {"module": mpe.__name__, "version": version("mpe2")},
        "vmas": None if vmas is None else {"version": version("vmas"), "torch": version("torch")},
        "seconds": seconds,
        "physics": physics,
        "sizes": [
            bench_size(n, scenario, seconds, ticks, vmas_envs=vmas_envs, physics=physics, batch=batch)
            for n in sizes
        ],
    }


def _rate(per_s: float) -> str:
    """A rate as the tables print it: one decimal, or two significant digits below one a second.

    >>> _rate(3578.34), _rate(0.0486)
    ('3,578.3', '0.049')
    """
    return f"{per_s:,.1f}" if per_s >= 1 else f"{per_s:.2g}"


def format_env(result: dict) -> str:
    """The table ``swarm bench env`` prints: at equal simulated time first, then per tick."""
    rows = [
        [
            f"{r['n']:,}",
            f"{r['ticks']}",
            f"{r['ours']['steps_per_s']:,.0f}",
            _rate(r["mpe"]["steps_per_s"]),
            f"{r['ratio']:,.2f}×",
            f"{r['ours_per_tick']['steps_per_s']:,.0f}",
            f"{r['ratio_per_tick']:,.2f}×",
            f"{r['run_step_us']:,.0f}",
            f"{100 * r['env_share']:.0f} %",
        ]
        for r in result["sizes"]
    ]
    physics = result.get("physics", "scenario")
    tick = f"{result['sizes'][0]['dt'] * 1e3:g} ms" if result["sizes"] else "one"
    lines = [
        f"swarm bench env: {result['scenario']} grown to N robots (followers driven by random actions), "
        f"beside {result['mpe']['module']} (mpe2 {result['mpe']['version']}) with N agents "
        "(continuous random actions; v3 and v4 share physics, dt and observation size)",
        f"physics: {physics}"
        + (
            " (0.1 s ticks, one substep: swarm.env.options.PHYSICS)"
            if physics == "fast"
            else " (its own ticks)"
        ),
        "ours/MPE compares equal simulated time: our step holds its action for `ticks` ticks, as many "
        f"as make MPE's dt; per tick, one {tick} tick against MPE's 0.1 s (unlike steps unless 0.1 s)",
        f"about {result['seconds']:g} s of stepping each env, in alternating turns; actions sampled "
        "beforehand; Run.step µs and env share: of our step at equal time",
        "",
        table(
            [
                "N",
                "ticks",
                "ours steps/s",
                "MPE steps/s",
                "ours/MPE",
                "ours ticks/s",
                "per tick",
                "Run.step µs",
                "env share",
            ],
            rows,
        ),
    ]
    vmas = result.get("vmas")
    if vmas is None:
        lines += ["", "VMAS not installed (pip install '.[vmas]'): left out"]
    else:
        lines += [
            "",
            f"beside VMAS {vmas['version']} (torch {vmas['torch']}, CPU, one thread) simple_spread, "
            "N agents, B copies stepped together; env-steps/s = batch steps × B; "
            "ours/VMAS at equal simulated time",
            table(
                ["N", "B", "VMAS env-steps/s", "ours steps/s", "ours/VMAS"],
                [
                    [
                        f"{r['n']:,}",
                        f"{v['envs']:,}",
                        _rate(v["env_steps_per_s"]),
                        f"{r['ours']['steps_per_s']:,.0f}",
                        f"{v['ratio']:,.2f}×",
                    ]
                    for r in result["sizes"]
                    for v in r["vmas"]
                ],
            ),
        ]
    batched = [(r, b) for r in result["sizes"] for b in r.get("batched", [])]
    if batched:
        vmas_envs = sorted({envs for r, _ in batched for envs in r["batched"][0]["ratio_vmas"]})
        lines += [
            "",
            "ours batched: B copies in a vector env, SuperSuit's (concat_vec_envs_v1) and ours "
            "(swarm.env.vector_env), split between worker processes; env-steps/s = batch steps × B; "
            "at equal simulated time",
            table(
                [
                    "N",
                    "vector env",
                    "B",
                    "workers",
                    "ours env-steps/s",
                    "ours/MPE",
                    *(f"ours/VMAS B={e}" for e in vmas_envs),
                ],
                [
                    [
                        f"{r['n']:,}",
                        b["via"],
                        f"{b['copies']:,}",
                        f"{b['workers']}",
                        f"{b['env_steps_per_s']:,.0f}",
                        f"{b['ratio_mpe']:,.2f}×",
                        *(f"{b['ratio_vmas'][e]:,.2f}×" if e in b["ratio_vmas"] else "-" for e in vmas_envs),
                    ]
                    for r, b in batched
                ],
            ),
        ]
    return "\n".join(lines)


_sizes = sizes_type(2, "3,10,100")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``swarm bench env``."""
    parser.add_argument(
        "--sizes",
        type=_sizes,
        default=DEFAULT_SIZES,
        metavar="N,N,...",
        help="swarm sizes (default 3,10,30,100)",
    )
    parser.add_argument(
        "--scenario", default="wedge", help="the shipped scenario (or TOML) grown (default wedge)"
    )
    parser.add_argument(
        "--seconds", type=float, default=2.0, help="seconds of stepping per env and size (default 2)"
    )
    parser.add_argument(
        "--ticks",
        type=int,
        help="ticks per step of ours (default: as many as make MPE's dt, equal simulated time)",
    )
    parser.add_argument(
        "--vmas-envs",
        type=sizes_type(1, "1,256", "copy"),
        default=DEFAULT_VMAS_ENVS,
        metavar="B,B,...",
        help="if VMAS is installed, time it in batches of these many copies (default 1,256)",
    )
    parser.add_argument(
        "--physics",
        choices=("scenario", "fast"),
        default="scenario",
        help="the env's physics option: the scenario's own 10 ms ticks, or fast (0.1 s ticks)",
    )
    parser.add_argument(
        "--batch",
        type=sizes_type(1, "16", "copy"),
        default=(),
        metavar="B,B,...",
        help="also time ours as B copies in SuperSuit's vector env and in ours (swarm.env.vector_env), "
        "over every core (default: not)",
    )
    parser.add_argument("--json", type=Path, help="also write the results to this JSON file")


def cmd_env(args: argparse.Namespace) -> int:
    """Run ``swarm bench env`` as ``args`` say, print the table, write the JSON if asked."""
    result = bench_env(
        args.sizes, args.scenario, args.seconds, args.ticks, args.vmas_envs, args.physics, args.batch
    )
    print(format_env(result))
    if args.json is not None:
        print(f"wrote {write_json(args.json, result)}")
    return 0
