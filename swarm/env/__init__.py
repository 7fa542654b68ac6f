"""The PettingZoo environment: any scenario as a multi-agent RL environment.

.. code-block:: python

    from swarm.env import parallel_env

    env = parallel_env("wedge", robots=10, controlled="followers", max_cycles=500)
    obs, infos = env.reset(seed=0)
    while env.agents:
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)
    env.close()

:func:`parallel_env` gives a :class:`pettingzoo.ParallelEnv`, :func:`env` the
same environment in the AEC form (``pettingzoo.utils.parallel_to_aec``). Each
episode is a :class:`swarm.run.runner.Run` of the scenario: the same pymunk world,
IMUs, eight-star symbols over the scenario's bus, reconstruction and
leadership as ``swarm run``; the policy's actions replace the wheel commands of
the robots it controls (``Run.step(drive=...)``), while every brain still
receives and reconstructs.

==================  ==========================================================================
agents              ``robot_<id>`` for each robot the policy may ever drive: with
                    ``controlled="followers"`` every robot but the leader, ``"leader"`` the
                    leader, ``"all"`` every robot; in a scenario with leadership (where any
                    robot may come to lead or follow) every robot. The set never changes
                    during an episode (SuperSuit's vector wrappers need that): an agent
                    whose robot does not hold a controlled role at the moment (a follower
                    that was elected leader, a crashed robot) stays, its action is ignored,
                    its reward is 0 and its observation says so (``is_controlled = 0``).
                    An action applies under the roles its agent last observed; a
                    handover inside the step takes effect on the next one. An agent left
                    out of the action dict runs its built-in brain for that step (and is
                    rewarded for it as usual, with no effort term).
action space        ``Box(-1, 1, (2,), float32)`` for every agent, in its robot's own
                    kinematics. ``[0]`` speed: ``+1`` full ahead (``max_speed``), ``-1``
                    full reverse (a diff drive reverses at full speed, a car at its
                    ``min_speed``), linear either side of 0 (stop). ``[1]`` turn: a
                    differential robot's yaw rate as a fraction of its turn in place
                    (``2·max_wheel_speed/track_width``); a car's steering angle as a
                    fraction of ``max_steer`` (a car holds its steering at standstill).
                    The fleet's limits (wheel speeds, accelerations, steering rate) still
                    apply, as for the built-in brains.
observation space   ``Box(-1, 1, (13 + 2·window + 3·neighbours,), float32)``, every value
                    clipped to ``[-1, 1]``; what the robot knows: its own pose as its brain has it
                    (its odometry, fused with its gyro under the ``odometry`` estimator;
                    the truth with ``perfect`` odometry and another estimator), its slot
                    in the same odometry frame, its neighbours as its range-and-bearing
                    sensor last read them when the scenario has one
                    (``follower.correction = "range_bearing"``: nearest as measured
                    first, lost or hidden ones absent), else where they truly are from
                    it (a perfect sensor with no range limit). Positions relative to the
                    robot, in its own frame (x ahead, y left), divided by ``distance`` (m); velocities
                    divided by its ``max_speed``. In order (names in
                    :func:`swarm.env.spaces.observation_fields`), first the vectors, each
                    as (ahead, left): its velocity; its formation slot (the latest point
                    of its reconstructed reference, ``follower.reference``) and the
                    slot's velocity; the last ``window`` points of that reference, oldest
                    first (the oldest repeated while fewer exist; a robot with no slot,
                    the leader, sees its own position: zeros); the ``neighbours`` nearest
                    robots (zeros where the swarm has fewer). Then the scalars: its yaw
                    rate over its fastest turn, cos and sin of its heading, the flags
                    ``is_leader``, ``is_controlled`` (its next action applies),
                    ``is_alive``, ``is_ackermann``, and a ``present`` flag per neighbour.
rewards             per agent and step, summed (rates are taken at the end of the step and
                    multiplied by its duration ``ticks·dt``, so a return does not depend
                    on ``ticks``): ``−formation·e·Δt`` with ``e`` the distance from its
                    slot in metres, the slot as it reconstructed it and its position as
                    its odometry says (what it can know; the true slot drifts away from
                    that with the leader's IMU bias and its own odometry's, which no
                    policy can see); a leader's ``e`` is its followers' mean: it is
                    rewarded for a swarm that keeps up; ``+progress·max(v_ahead, 0)/
                    max_speed·Δt`` for a leader only; ``−collision`` per contact it began
                    (robots, walls, obstacles); ``−effort·mean(action²)·Δt``. Weights
                    default to :class:`Weights`. ``info[agent]`` has every term
                    (``r_formation``, ``r_progress``, ``r_collision``, ``r_effort``) and
                    the metrics behind them (``formation_error``, ``collisions``,
                    ``effort``, ``progress``), its roles, and the time ``t``.
termination         for every agent at once (the swarm fails together) when the swarm has
                    had ``collision_limit`` collisions in the episode (a robot–robot
                    contact counts once), or a live follower is lost: farther than
                    ``lost_distance`` from its slot (``None`` turns either off).
                    ``info[agent]["ended"]`` says which. A robot crashed by the scenario
                    (``leadership.crashes``) does not end it: the scenario may restart it.
truncation          for every agent at once after ``max_cycles`` steps (default: the
                    scenario's duration after the warm-up).
state               ``state()``, in ``state_space`` = ``Box(-1, 1, (12·n,), float32)``: every
                    robot in the arena's frame, for centralised critics (true poses, the
                    slots, velocities, role flags; :func:`swarm.env.spaces.global_state`).
arrays              ``step_rows(actions)``: the same step with one row of ``actions`` per
                    agent (in ``possible_agents``' order), returning rows, for batching
                    code; :mod:`swarm.env.vector_env` steps many copies on every core.
==================  ==========================================================================

**Steps and time.** One step is one simulator tick (``world.dt``, 10 ms) by
default; ``ticks=k`` repeats each action for ``k`` ticks. ``reset`` runs the
leader's warm-up (``leader.warmup``, 2 s) with every robot at rest, as the
IMUs need to calibrate standing still, so an episode starts as the leader
starts moving.

**Options** (keywords of :func:`parallel_env`; an unknown one is an error naming
it): ``robots`` (grow the scenario to N robots, :func:`swarm.scenario.grow.grown`),
``controlled`` (``"followers"``), ``weights`` (a mapping of :class:`Weights`
fields), ``max_cycles`` (PettingZoo's name; ``max_steps`` is an alias),
``ticks`` (1), ``window`` (8), ``neighbours`` (4), ``distance`` (4 m),
``collision_limit`` (20), ``lost_distance`` (5 m), ``physics`` (``"scenario"``: its own
10 ms ticks; ``"fast"``: ticks of 0.1 s, one physics substep, so that one step is MPE's
``dt``: :data:`swarm.env.options.PHYSICS`),
``render_mode`` (``None``; ``rgb_array``: an
``H×W×3`` uint8 frame from matplotlib's Agg; ``human``: a matplotlib window,
drawn every step), and ``set``: scenario keys, as a mapping
``{"imu.preset": "noiseless"}`` or ``KEY=VALUE`` strings in TOML syntax (as
``swarm run --set``), checked as strictly as the file. The environment runs on
the in-process bus (``comms.transport = "local"``) unless ``set`` asks for
``"zenoh"``, and never writes logs or plots.

**Seeding.** ``reset(seed=s)`` builds the episode's run with seed ``s`` and seeds
each agent's action space with ``s + k`` (``k`` its index in
``possible_agents``), so two environments reset with one seed give identical
rollouts under sampled actions. Later ``reset()`` calls without a seed draw
the next episode's seed from a generator the environment owns, started from
``s`` (or from the scenario's own seed if it was never given one). Nothing
global is touched.

**Registry.** Importing this module registers every shipped scenario in
PettingZoo's registry (PettingZoo 1.28 and later) as ``swarm/<scenario>-v0``,
in both forms: ``pettingzoo.make("parallel", "swarm/relay-v0", robots=10)``
and ``pettingzoo.make("aec", "swarm/wedge-v0")`` build what
:func:`parallel_env` and :func:`env` build, with the same options.

**Versions.** ``swarm.env.swarm_v0`` is the versioned module (PettingZoo's
naming), the registry's ids end in ``-v0`` and ``metadata["name"]`` is
``swarm_v0``: all three change together when a trained policy would break.

**Pickling** (gymnasium's ``EzPickle``) keeps the configuration, not the episode: an unpickled
environment is a fresh one with the same scenario and options (Zenoh sessions
and pymunk spaces are rebuilt, not copied); reset it before stepping.

The package's modules: :mod:`swarm.env.core` (the environment),
:mod:`swarm.env.options`, :mod:`swarm.env.actions` (actions to twists),
:mod:`swarm.env.spaces` (observations, state), :mod:`swarm.env.references` (the
brains' slots and paths, kept by robot), :mod:`swarm.env.rewards`,
:mod:`swarm.env.render`, :mod:`swarm.env.registry`.
"""

from swarm.env.core import VERSION, SwarmEnv, env, heuristic_policy, parallel_env, raw_env
from swarm.env.options import Options, Weights
from swarm.env.registry import register_scenarios, registry_id

register_scenarios()

__all__ = [
    "VERSION",
    "Options",
    "SwarmEnv",
    "Weights",
    "env",
    "heuristic_policy",
    "parallel_env",
    "raw_env",
    "register_scenarios",
    "registry_id",
]
