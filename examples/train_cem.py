"""Learning that works: a cross-entropy-method search for a linear follower policy, in numpy alone.

Every follower of the swarm runs the same policy, linear in the part of its
observation that feedback needs (its own velocity and yaw rate, its slot and
the slot's velocity: :data:`FEATURES`) and squashed into the action box,
``a = tanh(W·o + b)`` (the turn scaled by :data:`REACH`); the search looks for
the ``W`` and ``b`` (16 numbers) that earn the swarm's return (the sum of
every follower's rewards) over a short episode. (The heading, the flags, the
path window and the neighbours are there for richer policies: in a linear
policy the constant ones act as extra biases that swamp the feedback at
first, and the search needs many times the episodes.)

1. sample a population of parameter vectors from a diagonal Gaussian;
2. run one episode with each, all on the same training seed, so that they
   differ only by their parameters (common random numbers);
3. refit the Gaussian to the best few (the elite, always with the best met so
   far), plus a little extra noise that fades, so that the search does not
   collapse early.

The best parameters met are then evaluated on seeds never trained on, beside
the two policies any learning must beat: zero actions (every follower stands
still while the leader drives away) and uniformly random actions. Everything
is seeded, so a run is reproducible exactly.

Run it (the defaults: ``wedge``, five followers, 8 rounds of 12 episodes of 3 s
at 20 Hz); it prints a line per round and saves the best policy found, with the
observation layout and environment options it expects
(:class:`swarm.env.policy.LinearPolicy`), then watch that file drive::

    python examples/train_cem.py --save cem_policy.npz
    python examples/train_cem.py --play cem_policy.npz --render

Measured with the defaults (96 training episodes, 22 s on two cores): the swarm's
return on the two evaluation seeds is −2.2 for the policy found, against −7.3
for zero actions and −6.4 for random ones (the built-in controller, for
scale: −0.4). ``tests/test_env_train.py`` runs 20 episodes of one follower, and
saves and loads a policy.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm.env.core import SwarmEnv, parallel_env
from swarm.env.policy import LinearPolicy
from swarm.env.spaces import observation_fields

Policy = Callable[[Mapping[str, NDArray[np.float32]]], dict[str, NDArray[np.float32]]]

INIT_STD = 1.0
"""The search's first spread: wide enough to try both signs of a gain, narrow enough not to saturate tanh."""

DISTANCE = 1.0
"""m: relative positions are observed in metres up to 1 m (clipped beyond), so small gains act on them."""

FAST_START = {"leader.warmup": 0.5, "estimator.calibrate_s": 0.4}
"""A shorter calibration at rest than the scenario's 2 s: the episodes are short and many."""


def env_options(ticks: int, physics: str = "scenario") -> dict[str, Any]:
    """What the policy learns under and a saved one is driven under: followers controlled, the fast
    start, and the env's ``physics`` (``"fast"``: 0.1 s ticks, about three times the steps a second)."""
    return {
        "controlled": "followers",
        "ticks": ticks,
        "distance": DISTANCE,
        "set": FAST_START,
        "physics": physics,
    }


def make_env(scenario: str, steps: int, ticks: int, physics: str = "scenario") -> SwarmEnv:
    """The training environment: followers controlled, ``steps`` steps of ``ticks`` ticks, no noise."""
    return parallel_env(scenario, max_cycles=steps, **env_options(ticks, physics))


FEATURES = ("v_forward", "v_left", "yaw_rate", "slot_x", "slot_y", "slot_vx", "slot_vy")
"""The observation's fields the policy reads."""

SIZE = len(FEATURES)

REACH = np.array([1.0, 0.25])
"""The policy's reach in each action: all of the speed, a quarter of the turn.

A differential robot's full turn is its turn in place (10 rad/s for the paper's
car): tracking needs a fraction of it, and a policy that can spin at full rate
spins for most of the parameters the search tries first.
"""


def linear(theta: NDArray[np.float64], env: SwarmEnv, scenario: str) -> LinearPolicy:
    """The shared linear policy of parameters ``theta`` (``W`` row by row, then ``b``) for ``env``.

    It records ``env``'s observation layout and the options a saved copy must be driven under.
    """
    fields = observation_fields(env.options.window, env.options.neighbours)
    options = {"scenario": scenario, **env_options(env.options.ticks, env.options.physics)}
    return LinearPolicy.from_vector(theta, FEATURES, fields, REACH, options)


def _sampled(env: SwarmEnv) -> dict[str, NDArray[np.float32]]:
    """Uniformly random actions, from the action spaces (seeded by ``reset``)."""
    return {a: env.action_space(a).sample() for a in env.agents}


def episode(env: SwarmEnv, policy: Policy | None, seed: int) -> float:
    """The swarm's return of one episode; ``policy=None`` samples random actions from the spaces."""
    obs, _ = env.reset(seed=seed)
    total = 0.0
    while env.agents:
        actions = policy(obs) if policy is not None else _sampled(env)
        obs, rewards, _, _, _ = env.step(actions)
        total += sum(rewards.values())
    return total


def search(
    env: SwarmEnv,
    scenario: str,
    iterations: int,
    population: int,
    elite: int,
    seed: int,
    progress: bool = True,
) -> tuple[LinearPolicy, list[float]]:
    """The best policy met by the search on ``env``, and the best return of each round.

    With ``progress`` a line per round (its mean and best return, the best so far)
    goes to stdout as the round ends: a search runs for minutes.
    """
    if not 1 <= elite <= population:
        raise ValueError(f"elite must be between 1 and population ({population}), got {elite}")
    if iterations < 1:
        raise ValueError(f"iterations must be at least 1, got {iterations}")
    rng = np.random.Generator(np.random.PCG64(seed))
    mean = np.zeros(2 * SIZE + 2)
    std = np.full_like(mean, INIT_STD)
    best, best_return, history = mean.copy(), -np.inf, []
    for k in range(iterations):
        candidates = mean + std * rng.standard_normal((population, mean.size))
        returns = np.array([episode(env, linear(theta, env, scenario).act, seed) for theta in candidates])
        if returns.max() > best_return:
            best, best_return = candidates[int(np.argmax(returns))], float(returns.max())
        # Refit to the elite, the best met so far among them (so a round cannot lose it).
        top = np.vstack([best, candidates[np.argsort(returns)[::-1][: elite - 1]]])
        mean = top.mean(axis=0)
        std = top.std(axis=0) + 0.1 / (k + 1)  # extra noise that fades: no early collapse
        history.append(float(returns.max()))
        if progress:
            print(
                f"generation {k + 1}/{iterations}: mean return {returns.mean():.3f}, "
                f"best {returns.max():.3f} (best so far {best_return:.3f})",
                flush=True,
            )
    return linear(best, env, scenario), history


def main(
    iterations: int = 8,
    population: int = 12,
    elite: int = 3,
    steps: int = 60,
    ticks: int = 5,
    scenario: str = "wedge",
    seed: int = 0,
    eval_seeds: tuple[int, ...] = (101, 102),
    save: str | Path | None = None,
    progress: bool = True,
    physics: str = "scenario",
) -> dict:
    """Search, save the best policy found, then evaluate it against the zero and random policies.

    Args:
        iterations: rounds of sampling and refitting (the budget, with ``population``).
        population: parameter vectors tried per round.
        elite: how many of the best the Gaussian is refitted to.
        steps: steps per episode (``steps · ticks`` ticks of simulated time).
        ticks: simulator ticks per step (each action is held that long).
        scenario: the shipped scenario trained on.
        seed: seeds the search and the training episodes.
        eval_seeds: the episodes the three policies are compared on.
        save: where to write the policy found (:meth:`LinearPolicy.save`); ``None``: nowhere.
        progress: print a line per round.
        physics: the env's option: the scenario's 10 ms ticks, or ``"fast"`` (0.1 s ticks).

    Returns:
        ``{"zero", "random", "cem"}``: mean returns on ``eval_seeds``; ``"history"``:
        the best return of each round on the training seed; ``"policy"``: the file
        written (or ``None``).
    """
    env = make_env(scenario, steps, ticks, physics)
    try:
        policy, history = search(env, scenario, iterations, population, elite, seed, progress)
        written = str(policy.save(save)) if save is not None else None
        zero = linear(np.zeros(2 * SIZE + 2), env, scenario)
        result = {
            "zero": float(np.mean([episode(env, zero.act, s) for s in eval_seeds])),
            "random": float(np.mean([episode(env, None, s) for s in eval_seeds])),
            "cem": float(np.mean([episode(env, policy.act, s) for s in eval_seeds])),
            "history": history,
            "policy": written,
        }
    finally:
        env.close()
    return result


def play(path: str | Path, seeds: tuple[int, ...], steps: int | None = None, render: bool = False) -> dict:
    """Drive the swarm with a saved policy, in the environment it was trained in: its return per seed.

    ``steps=None`` runs the scenario's whole duration; ``render`` draws each step in
    a matplotlib window.
    """
    policy = LinearPolicy.load(path)
    env = policy.make_env(max_cycles=steps, render_mode="human" if render else None)
    try:
        return {str(s): episode(env, policy.act, s) for s in seeds}
    finally:
        env.close()


def _arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=8)
    parser.add_argument("--population", type=int, default=12)
    parser.add_argument("--elite", type=int, default=3)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--ticks", type=int, default=5)
    parser.add_argument("--scenario", default="wedge")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--physics", choices=("scenario", "fast"), default="scenario", help="fast: 0.1 s ticks"
    )
    parser.add_argument("--save", type=Path, default=Path("cem_policy.npz"), help="where the policy goes")
    parser.add_argument("--play", type=Path, metavar="FILE", help="no search: drive with a saved policy")
    parser.add_argument("--render", action="store_true", help="with --play: watch it in a window")
    return parser.parse_args()


if __name__ == "__main__":
    args = _arguments()
    if args.play is not None:
        print(json.dumps(play(args.play, (101, 102), render=args.render), indent=2))
    else:
        options = {k: v for k, v in vars(args).items() if k not in ("play", "render")}
        print(json.dumps(main(**options), indent=2))
