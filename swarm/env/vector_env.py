"""Many copies of a scenario's environment as one vector environment, on worker processes.

What RL libraries get from ``supersuit.concat_vec_envs_v1(supersuit.pettingzoo_env_to_vec_env_v1(env),
copies, num_cpus=workers, base_class="gymnasium")``, and the same numbers, but cheaper: every agent
of every copy is one row of the batch (``num_envs = copies × agents``), a finished copy starts its
next episode at once (its last observation in its agents' infos, ``terminal_observation``), and
copy ``i`` of ``reset(seed=s)`` is seeded ``s + i``. Each worker process hosts a share of the copies
and steps them one after the other through the environment's own API; the actions, observations,
rewards and flags cross between the processes in shared memory, so a step costs the parent two
messages per worker, not a pickle of every array. SuperSuit's wrappers cost about a third of a
step at ten agents and its workers gained nothing on two cores (docs/benchmarks.md). It answers
SuperSuit's vector env's protocol (``step_async``/``step_wait``, ``env_is_wrapped``, ``num_envs``,
one agent's spaces).

This is not VMAS's batching (one kernel call per stage for every copy): each copy is still a
:class:`swarm.run.runner.Run` of its own, stepped whole. The processes only put the cores to use.

.. code-block:: python

    from swarm.env.vector_env import vector_env

    envs = vector_env("wedge", copies=8, workers=2, robots=10, physics="fast")
    obs, infos = envs.reset(seed=0)  # (8 × 9, obs size): the nine followers of each copy
    obs, rewards, terminations, truncations, infos = envs.step(actions)  # actions (72, 2)
    envs.close()
"""

from __future__ import annotations

import contextlib
import itertools
import multiprocessing
import os
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from comms import checks
from swarm.env.core import SwarmEnv


class SwarmVectorEnv:
    """``copies`` copies of ``SwarmEnv(scenario, **options)`` on ``workers`` processes; see the module.

    Args:
        scenario: a shipped scenario's name or a scenario file, as :class:`swarm.env.core.SwarmEnv` takes it.
        copies: how many copies are stepped together.
        workers: processes hosting them (default: one per core, at most one per copy).
        **options: the environment's options (:class:`swarm.env.options.Options`).

    Attributes:
        num_envs: rows of a batch, ``copies × agents``.
        observation_space, action_space: one agent's (every agent's is the same).
        agents: ``possible_agents`` of one copy, the order of each copy's rows.
        metadata, render_mode: the environment's metadata; ``None`` (a vector env does not draw).

    Raises:
        ValueError: bad ``copies`` or ``workers``, a ``render_mode``, or options the environment refuses.
    """

    def __init__(self, scenario: str = "wedge", copies: int = 8, workers: int | None = None, **options: Any):
        checks.whole("copies", copies, least=1)
        workers = min(copies, os.cpu_count() or 1) if workers is None else workers
        checks.whole("workers", workers, least=1)
        workers = min(workers, copies)
        probe = SwarmEnv(scenario, **options)  # the options are checked here, in this process
        if probe.render_mode is not None:
            raise ValueError("a vector env does not draw: leave render_mode out (render an env of its own)")
        self.agents = list(probe.possible_agents)
        self.observation_space: spaces.Box = probe.observation_space(self.agents[0])
        self.action_space: spaces.Box = probe.action_space(self.agents[0])
        self.metadata = probe.metadata
        self.render_mode = None  # no drawing: render one environment of its own to watch it
        probe.close()
        self.copies, self.per_copy = copies, len(self.agents)
        self.num_envs = copies * self.per_copy
        size = self.observation_space.shape[0]
        shapes = {
            "obs": ((self.num_envs, size), np.float32),
            "actions": ((self.num_envs, 2), np.float32),
            "rewards": ((self.num_envs,), np.float32),
            "terminations": ((self.num_envs,), np.uint8),
            "truncations": ((self.num_envs,), np.uint8),
        }
        # The platform's way to start processes (fork on Linux: the workers inherit the loaded kernels;
        # where it is spawn or forkserver, a script must guard its main code, as for any multiprocessing).
        context = multiprocessing.get_context()
        # Shared with the workers, who are handed them when they start (no names to clean up after).
        buffers = {
            name: context.RawArray("b", _nbytes(shape, dtype)) for name, (shape, dtype) in shapes.items()
        }
        self._arrays = {name: _view(buffers[name], shape, dtype) for name, (shape, dtype) in shapes.items()}
        bounds = np.linspace(0, copies, workers + 1).round().astype(int).tolist()
        self._shares = list(itertools.pairwise(bounds))
        self._pipes: list[Connection] = []
        self._workers = []
        layout = {
            name: (buffers[name], shape, np.dtype(dtype).str) for name, (shape, dtype) in shapes.items()
        }
        for lo, hi in self._shares:
            mine, theirs = context.Pipe()
            worker = context.Process(
                target=_serve, args=(theirs, scenario, options, lo, hi, self.per_copy, layout), daemon=True
            )
            worker.start()
            theirs.close()
            self._pipes.append(mine)
            self._workers.append(worker)
        self._closed = False
        self._gather()  # each worker has built its copies (or says why not)

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[NDArray[np.float32], list[dict]]:
        """Start every copy's episode: copy ``i`` with ``seed + i``, or each from its own generator
        (``options``: accepted for the API and ignored, as the environment's own ``reset`` does).

        Returns:
            ``(observations, infos)``: ``(num_envs, size)`` float32 (a copy) and one dict per row.
        """
        if seed is not None:
            checks.whole("seed", seed)
        for pipe, (lo, _) in zip(self._pipes, self._shares, strict=True):
            pipe.send(("reset", None if seed is None else int(seed) + lo))
        infos = self._gather()  # the workers have written their rows
        return self._arrays["obs"].copy(), infos

    def step(
        self, actions: ArrayLike
    ) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.uint8], NDArray[np.uint8], list[dict]]:
        """Step every copy with its rows of ``actions`` (``(num_envs, 2)``): :meth:`step_async`, then
        :meth:`step_wait`.

        Returns:
            ``(observations, rewards, terminations, truncations, infos)`` as SuperSuit's vector env
            gives them: float32, float32, uint8, uint8 arrays of ``num_envs`` rows (copies) and a
            dict per row. A copy whose episode ended has started its next one: its observations are
            the new episode's, its last ones in ``infos[row]["terminal_observation"]``.

        Raises:
            ValueError: ``actions`` not ``(num_envs, 2)`` finite numbers.
        """
        self.step_async(actions)
        return self.step_wait()

    def step_async(self, actions: ArrayLike) -> None:
        """Hand the workers ``actions`` and let them step (the caller may work meanwhile)."""
        a = np.asarray(actions, dtype=np.float32)
        if a.shape != (self.num_envs, 2) or not np.isfinite(a).all():
            raise ValueError(
                f"actions must be {self.num_envs} rows of two finite numbers, got shape {a.shape}"
            )
        self._arrays["actions"][:] = a
        for pipe in self._pipes:
            pipe.send(("step", None))

    def step_wait(
        self,
    ) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.uint8], NDArray[np.uint8], list[dict]]:
        """What the step :meth:`step_async` started returns (see :meth:`step`)."""
        infos = self._gather()
        out = self._arrays
        return (
            out["obs"].copy(),
            out["rewards"].copy(),
            out["terminations"].copy(),
            out["truncations"].copy(),
            infos,
        )

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        """No row is a wrapped gymnasium env (SuperSuit's vector env answers the same)."""
        return [False] * self.num_envs

    def _gather(self) -> list[dict]:
        """Every worker's answer, in the order of the rows; a worker's failure raised here."""
        infos: list[dict] = []
        for pipe in self._pipes:
            try:
                kind, value = pipe.recv()
            except EOFError:
                self.close()
                raise RuntimeError("a worker of the vector environment died") from None
            if kind == "error":
                self.close()
                raise RuntimeError(f"a worker of the vector environment failed: {value}")
            infos += value
        return infos

    def close(self) -> None:
        """Stop the workers (again: nothing)."""
        if self._closed:
            return
        self._closed = True
        for pipe in self._pipes:
            with contextlib.suppress(BrokenPipeError, OSError):  # a worker that died has no pipe
                pipe.send(("close", None))
        for worker in self._workers:
            worker.join(timeout=10)
            if worker.is_alive():
                worker.kill()

    def __del__(self) -> None:
        if hasattr(self, "_closed"):
            self.close()


def vector_env(
    scenario: str = "wedge", copies: int = 8, workers: int | None = None, **options: Any
) -> SwarmVectorEnv:
    """``copies`` copies of the scenario's environment on ``workers`` processes (:class:`SwarmVectorEnv`)."""
    return SwarmVectorEnv(scenario, copies, workers, **options)


def _serve(
    pipe: Connection,
    scenario: str,
    options: dict,
    lo: int,
    hi: int,
    per_copy: int,
    layout: dict[str, tuple[Any, tuple[int, ...], str]],
) -> None:
    """A worker: copies ``lo … hi − 1``, their rows of the shared arrays, until told to close."""
    arrays = {name: _view(buffer, shape, np.dtype(dtype)) for name, (buffer, shape, dtype) in layout.items()}
    rows = slice(lo * per_copy, hi * per_copy)
    obs, actions, rewards = (arrays[f][rows] for f in ("obs", "actions", "rewards"))
    terminations, truncations = arrays["terminations"][rows], arrays["truncations"][rows]
    try:
        envs = [SwarmEnv(scenario, **options) for _ in range(hi - lo)]
    except Exception as exc:  # said to the parent, which raises it
        pipe.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    agents = envs[0].possible_agents
    pipe.send(("ok", []))
    while True:
        command, value = pipe.recv()
        if command == "close":
            return
        try:
            infos: list[dict] = []
            for k, env in enumerate(envs):
                own = slice(k * per_copy, (k + 1) * per_copy)
                if command == "reset":
                    observed, info = _in_order(*env.reset(seed=None if value is None else value + k), agents)
                    rewards[own], terminations[own], truncations[own] = 0.0, 0, 0
                else:
                    observed, rewards[own], ended, cut, info = env.step_rows(actions[own])
                    terminations[own], truncations[own] = ended, cut
                    if ended or cut:  # the episode is over: the next one starts now, as in SuperSuit's
                        for agent_info, last in zip(info, observed, strict=True):
                            agent_info["terminal_observation"] = last
                        observed, started = _in_order(*env.reset(), agents)
                        info = [{**i, **j} for i, j in zip(info, started, strict=True)]
                obs[own] = observed
                infos += info
            pipe.send(("ok", infos))
        except Exception as exc:  # said to the parent, which raises it
            pipe.send(("error", f"{type(exc).__name__}: {exc}"))


def _in_order(observations: dict, infos: dict, agents: list[str]) -> tuple[list, list[dict]]:
    """A reset's observations and infos by agent as lists in the order of ``agents``."""
    return [observations[a] for a in agents], [infos[a] for a in agents]


def _nbytes(shape: tuple[int, ...], dtype: type) -> int:
    return max(1, int(np.prod(shape)) * np.dtype(dtype).itemsize)


def _view(buffer: Any, shape: tuple[int, ...], dtype: Any) -> np.ndarray:
    """The shared ``buffer`` as an array of ``shape`` and ``dtype``."""
    return np.frombuffer(buffer, dtype=dtype, count=int(np.prod(shape))).reshape(shape)
