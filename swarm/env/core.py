"""The environment itself: a scenario's :class:`~swarm.run.runner.Run` behind PettingZoo's parallel API.

What it is (agents, spaces, rewards, termination, seeding, pickling) is
documented in :mod:`swarm.env`; the options are :mod:`swarm.env.options`'s,
the observations :mod:`swarm.env.spaces`'s, the reward's terms
:mod:`swarm.env.rewards`'s.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from gymnasium import logger, spaces
from gymnasium.utils import EzPickle
from numpy.typing import NDArray
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec, parallel_to_aec_wrapper

from comms import checks
from swarm.env import rewards
from swarm.env.actions import ActionReader, ActionScale, from_twist, to_twist
from swarm.env.options import BASE_SET, PHYSICS, RENDER_MODES, Options
from swarm.env.references import References
from swarm.env.spaces import STATE_FIELDS, Observer, Situation, global_state, sighted
from swarm.run.runner import Run
from swarm.scenario.configs import scene_of
from swarm.scenario.grow import grown
from swarm.scenario.spec import Scenario, load, robot_limits
from swarm.sim.kinematics import Fleet
from swarm.sim.world import Collision

VERSION = 0
"""The environment's version: ``swarm_v0`` in its metadata, ``-v0`` in the registry's ids."""


class SwarmEnv(ParallelEnv, EzPickle):
    """A scenario as a parallel multi-agent environment; see the module's documentation.

    Args:
        scenario: a shipped scenario's name or a path to a scenario file.
        **options: see :class:`Options`.

    Attributes:
        scenario: the scenario as run (overrides applied, grown if ``robots`` was given).
        run: the current episode's :class:`swarm.run.runner.Run` (``None`` before the first reset).
        options: the validated options.
    """

    metadata: ClassVar[dict] = {
        "name": f"swarm_v{VERSION}",
        "render_modes": list(RENDER_MODES),
        "render_fps": 25,
        "is_parallelizable": True,
    }

    def __init__(self, scenario: str | Path = "wedge", **options: Any) -> None:
        # Pickled as its configuration (gymnasium's EzPickle, as MPE2 does): runs and sessions are
        # rebuilt on unpickling, not copied.
        EzPickle.__init__(self, str(scenario), **options)
        self.options = opts = Options.parse(options)
        sc = load(scenario, [*BASE_SET, *PHYSICS[opts.physics], *opts.set])
        self.scenario: Scenario = grown(sc, opts.robots) if opts.robots is not None else sc
        robots = self.scenario.expanded_robots()
        self.n = len(robots)
        self.scale = ActionScale.of(Fleet([robot_limits(r) for r in robots]))
        self.radii = np.array([r.radius for r in robots])
        dt = self.scenario.world.dt
        self.warmup_ticks = math.ceil(self.scenario.leader.warmup / dt - 1e-9)
        self.step_s = dt * opts.ticks
        remaining = self.scenario.duration - self.warmup_ticks * dt
        self.max_cycles = opts.max_cycles or max(1, math.floor(remaining / self.step_s + 1e-9))
        ids = self._candidates()
        if not ids:
            raise ValueError(
                f"{self.scenario.name}: no robot can be controlled with controlled={opts.controlled!r}"
            )
        self._everyone = np.ones(self.n, dtype=bool)
        self.possible_agents = [f"robot_{i}" for i in ids]
        self._read_actions = ActionReader(self.possible_agents, np.array(ids), self.n)
        self._candidate = self._read_actions.everyone
        self._rows = self._read_actions.rows
        self._observe = Observer(self.scale, opts.distance, opts.window, opts.neighbours)
        w, dt = opts.weights, self.step_s
        self._weights = np.array([-w.formation * dt, w.progress * dt, -w.collision, -w.effort * dt])
        size = self._observe.size
        self._observation_spaces = {
            a: spaces.Box(-1.0, 1.0, (size,), np.float32) for a in self.possible_agents
        }
        self._action_spaces = {a: spaces.Box(-1.0, 1.0, (2,), np.float32) for a in self.possible_agents}
        self.state_space = spaces.Box(-1.0, 1.0, (len(STATE_FIELDS) * self.n,), np.float32)
        self.render_mode = opts.render_mode
        self.agents: list[str] = []
        self.run: Run | None = None
        self._renderer = None
        self._seeds: np.random.Generator | None = None

    def state(self) -> NDArray[np.float32]:
        """The whole swarm now, for a centralised critic (see the module's table: state).

        Raises:
            RuntimeError: before :meth:`reset`.
        """
        if self.run is None:
            raise RuntimeError("call reset() before asking for the state")
        return global_state(self._now, self.scenario.world.arena, self.scale, self._references.has_slot)

    def _candidates(self) -> list[int]:
        """The robots the policy may ever drive (see the table: agents)."""
        sc, everyone = self.scenario, list(range(self.n))
        if self.options.controlled == "all" or sc.leadership.enabled:
            return everyone
        if self.options.controlled == "leader":
            return [sc.leader.robot]
        return [i for i in everyone if i != sc.leader.robot]

    # -- spaces -----------------------------------------------------------------------------------

    def observation_space(self, agent: str) -> spaces.Box:
        """The agent's observation space (the same object every call, so seeding it sticks)."""
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        """The agent's action space (the same object every call, so seeding it sticks)."""
        return self._action_spaces[agent]

    # -- episode ------------------------------------------------------------------------------------

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, dict]]:
        """Start an episode: a new run with this seed, through the warm-up at rest.

        Args:
            seed: the run's seed (see the module's Seeding); ``None``: the next from the env's own generator.
            options: accepted for the API and ignored (the options are the constructor's).
        """
        if seed is not None:
            checks.whole("seed", seed)
            episode = int(seed)
            self._seeds = np.random.Generator(np.random.PCG64(episode))
            for k, agent in enumerate(self.possible_agents):
                self._action_spaces[agent].seed(episode + k)
        elif self._seeds is None:
            episode = self.scenario.seed
            self._seeds = np.random.Generator(np.random.PCG64(episode))
        else:
            episode = int(self._seeds.integers(2**31))
        self._close_run()
        dt = self.scenario.world.dt
        duration = (self.warmup_ticks + self.max_cycles * self.options.ticks) * dt
        self.run = run = Run(
            self.scenario, Path(tempfile.gettempdir()) / "swarm-env", seed=episode, duration=duration
        )
        for _ in range(self.warmup_ticks):
            run.step()
        run.world.drain_collisions()  # the warm-up's, at rest: not the episode's
        self._episode_collisions = 0
        self._steps = 0
        self._references = References(self.n, self.options.window)
        self._follower = np.zeros(self.n, dtype=bool)  # live robots with a slot that do not lead
        self.agents = self.possible_agents[:]
        situation = self._now = self._situation()
        zero = np.zeros(self.n)
        error = self._formation_error(situation)
        infos = self._infos(self._ledger(situation, ~self._everyone, (error, zero, zero, zero)), "")
        if self.render_mode == "human":
            self.render()
        return self._split(self._observe(situation)), infos

    def step(
        self, actions: Mapping[str, Any]
    ) -> tuple[
        dict[str, NDArray[np.float32]], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict]
    ]:
        """Drive the controlled robots with ``actions`` for ``ticks`` ticks; see the module's table.

        Raises:
            RuntimeError: before :meth:`reset`, or after the episode ended.
            ValueError: an unknown agent, or an action that is not two finite numbers.
        """
        self._check_running()
        observed, reward, ended, truncated, ledger = self._advance(*self._read_actions(actions))
        infos = self._infos(ledger, ended)
        obs = self._split(observed)
        rewards = dict(zip(self.agents, reward[self._rows].tolist(), strict=True))
        terminations = dict.fromkeys(self.agents, bool(ended))
        truncations = dict.fromkeys(self.agents, truncated)
        if ended or truncated:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def step_rows(
        self, actions: NDArray[np.floating]
    ) -> tuple[NDArray[np.float32], NDArray[np.float64], bool, bool, list[dict]]:
        """:meth:`step` with every agent's action as a row of ``actions`` (``(agents, 2)``, in the order
        of ``possible_agents``), for code that batches: the same step, in arrays.

        Returns:
            ``(observations, rewards, terminated, truncated, infos)``: ``(agents, size)`` float32 and
            ``(agents,)`` rows, whether the episode terminated or was truncated (every agent alike),
            and each agent's info in order.

        Raises:
            RuntimeError: before :meth:`reset`, or after the episode ended.
            ValueError: ``actions`` is not a row of two finite numbers per agent.
        """
        self._check_running()
        observed, reward, ended, truncated, ledger = self._advance(*self._read_actions.from_rows(actions))
        infos = list(self._infos(ledger, ended).values())
        if ended or truncated:
            self.agents = []
        return observed[self._rows], reward[self._rows], bool(ended), truncated, infos

    def _check_running(self) -> None:
        if self.run is None:
            raise RuntimeError("call reset() before step()")
        if not self.agents:
            raise RuntimeError("the episode is over (every agent terminated or truncated): call reset()")

    def _advance(
        self, action: NDArray[np.float64], given: NDArray[np.bool_]
    ) -> tuple[NDArray[np.float32], NDArray[np.float64], str, bool, NDArray[np.float64]]:
        """One step: the robots ``given`` an action driven by their rows of ``action`` (``(n, 2)``, by
        robot, in the box) for ``ticks`` ticks; the observations, rewards, why it ended (or ``""``),
        whether it is truncated, and the ledger, all by robot."""
        run = self.run
        role = self._role  # the controlled roles the agents observed: rewarded, and whoever drives
        drive = given & role
        v, omega = to_twist(action, self.scale, clipped=True)
        for _ in range(self.options.ticks):
            run.step((v, omega, drive))
        collisions = self._collisions(run.world.drain_collisions())
        self._steps += 1

        situation = self._now = self._situation()
        observed = self._observe(situation)
        error = self._formation_error(situation)
        # v_forward / max_speed, as observed: a leader's progress (masks multiply: both terms are ≥ 0)
        progress = np.maximum(observed[:, 0], 0.0) * situation.is_leader
        effort = (action * action).sum(axis=1) * (0.5 * drive)
        ledger = self._ledger(situation, role, (error, progress, collisions, effort))
        ended = self._ended(error)
        truncated = not ended and self._steps >= self.max_cycles
        reward = ledger[:, 4:8].sum(axis=1)  # the four terms
        if self.render_mode == "human":
            self.render()
        return observed, reward, ended, truncated, ledger

    def _collisions(self, events: list[Collision]) -> NDArray[np.float64]:
        """Contacts each robot began in this step, all kinds together, from the world's events.

        Also counts them into the episode's total, where a robot–robot contact counts once.
        """
        collisions = np.zeros(self.n)
        for _, a, b, _ in events:
            collisions[a] += 1
            if b is not None:
                collisions[b] += 1
        self._episode_collisions += len(events)
        return collisions

    def _situation(self) -> Situation:
        """The robots' state, roles, slots and windows now (a :class:`swarm.env.spaces.Situation`).

        Views of the live arrays (the world's, the env's references; the robots'
        own poses are a fresh array when they fuse their own): read before the
        next step, as the observations, rewards, state and render do.
        """
        run = self.run
        world, odometry = run.world, run.odometry
        alive = run.leadership.alive if run.leadership is not None else self._everyone
        self._lead = lead = run.current_leader
        is_leader = np.zeros(self.n, dtype=bool)
        if lead is not None:
            is_leader[lead] = True
        controlled = self.options.controlled
        role = ~is_leader if controlled == "followers" else is_leader if controlled == "leader" else alive
        self._role = role & alive & self._candidate
        own_pose = run.own_poses()  # what each brain tracks its slot from
        refs = self._references
        refs.update(run.follower_brains(), own_pose)
        self._follower = refs.has_slot & ~is_leader & alive
        if own_pose is world.pose:  # perfect odometry, and no pose of its own: the truth
            own_velocity = world.velocity
        else:  # the body velocity the wheels measured, turned by the heading the robot believes
            forward, heading = odometry.body_velocity()[:, 0], own_pose[:, 2]
            own_velocity = np.column_stack(
                [forward * np.cos(heading), forward * np.sin(heading), odometry.yaw_rate()]
            )
        return Situation(
            world.pose,
            world.velocity,
            is_leader,
            self._role,
            alive,
            refs.slot,
            refs.slot_velocity,
            refs.path,
            own_pose,
            own_velocity,
            None if run.sensors is None else sighted(run.readings, self.n, self._observe.near),
        )

    def _formation_error(self, s: Situation) -> NDArray[np.float64]:
        """:func:`swarm.env.rewards.formation_error` of the followers :meth:`_situation` counted last.

        Each robot's distance from its slot from where its brain thinks it is, the
        tracking error its observation shows (with perfect odometry and no fusion, the truth).
        """
        return rewards.formation_error(s.slot, s.odometry_pose[:, :2], self._follower, self._lead)

    def _ledger(
        self, s: Situation, role: NDArray[np.bool_], metrics: tuple[NDArray[np.float64], ...]
    ) -> NDArray[np.float64]:
        """:func:`swarm.env.rewards.ledger` for the roles the agents observed (``role``)."""
        return rewards.ledger(self._weights, role, s.is_leader, s.is_alive, metrics)

    def _infos(self, ledger: NDArray[np.float64], ended: str) -> dict[str, dict]:
        """:func:`swarm.env.rewards.infos` of the agents' rows of ``ledger``."""
        return rewards.infos(ledger[self._rows].tolist(), self.possible_agents, self.run.world.t, ended)

    def _ended(self, error: NDArray[np.float64]) -> str:
        """Why the episode terminates now (``error`` the formation errors now), or ``""``."""
        limit, lost = self.options.collision_limit, self.options.lost_distance
        if limit is not None and self._episode_collisions >= limit:
            return "collisions"
        if lost is not None and np.count_nonzero((error > lost) & self._follower):
            return "lost"
        return ""

    def _split(self, obs: NDArray[np.float32]) -> dict[str, NDArray[np.float32]]:
        return dict(zip(self.possible_agents, obs[self._rows], strict=True))

    # -- the built-in controller as a policy ---------------------------------------------------------

    def heuristic_actions(self) -> dict[str, NDArray[np.float32]]:
        """The built-in tracking controller's commands as normalised actions, for the controlled followers.

        Each follower brain's own pure pursuit (``FollowerFlock.commands``) towards its
        reconstructed slots, mapped into the action space; agents without one (a
        leader, a robot without a brain or still calibrating) are left out, so
        they run their built-in brains.
        """
        if self.run is None:
            raise RuntimeError("call reset() before asking for actions")
        v, omega = np.zeros(self.n), np.zeros(self.n)
        chosen = np.zeros(self.n, dtype=bool)
        pose = self.run.own_poses()  # what each brain steers by
        for view in self.run.follower_brains():
            robots = view.robots
            if view.ready and self._role[robots].any():
                every_v, every_omega = view.brain.commands(pose[np.asarray(view.brain.robots, dtype=np.intp)])
                v[robots], omega[robots] = every_v[view.rows], every_omega[view.rows]
                chosen[robots] = self._role[robots]
        actions = from_twist(v, omega, self.scale, self.run.world.fleet.steer_target).astype(np.float32)
        robots = self._read_actions.robots
        return {self.possible_agents[k]: actions[i] for k, i in enumerate(robots) if chosen[i]}

    # -- rendering, closing, pickling ----------------------------------------------------------------

    def render(self) -> NDArray[np.uint8] | None:
        """Draw the swarm: an ``H×W×3`` uint8 frame for ``rgb_array``, a window for ``human``."""
        if self.render_mode is None:
            logger.warn("render() called without a render_mode: pass render_mode='rgb_array' or 'human'")
            return None
        if self.run is None:
            raise RuntimeError("call reset() before render()")
        if self._renderer is None:
            from swarm.env.render import Renderer  # matplotlib only when drawing

            obstacles, _ = scene_of(self.scenario)
            self._renderer = Renderer(self.render_mode, self.scenario.world.arena, obstacles, self.radii)
        return self._renderer.draw(self._situation(), self._references.has_slot.copy(), self.run.world.t)

    def _close_run(self) -> None:
        if self.run is not None:
            self.run.close()
            self.run = None

    def close(self) -> None:
        """Close the run's buses (Zenoh sessions are sockets and threads) and any window."""
        self._close_run()
        self.agents = []
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def parallel_env(scenario: str | Path = "wedge", **options: Any) -> SwarmEnv:
    """The scenario as a :class:`pettingzoo.ParallelEnv`; ``options`` as in the module's documentation."""
    return SwarmEnv(scenario, **options)


def env(scenario: str | Path = "wedge", **options: Any) -> AECEnv:
    """The scenario as a :class:`pettingzoo.AECEnv` (the parallel env through ``parallel_to_aec``)."""
    return parallel_to_aec(SwarmEnv(scenario, **options))


def raw_env(scenario: str | Path = "wedge", **options: Any) -> AECEnv:
    """The AEC form without PettingZoo's order-enforcing wrapper, as ``raw_env`` is in PettingZoo's envs."""
    return parallel_to_aec_wrapper(SwarmEnv(scenario, **options))


def heuristic_policy(environment: SwarmEnv | AECEnv) -> dict[str, NDArray[np.float32]]:
    """The built-in controller as a policy: :meth:`SwarmEnv.heuristic_actions` of a parallel or AEC env."""
    return environment.unwrapped.heuristic_actions()
