"""swarm.env.vector_env: copies of a scenario's environment on worker processes, SuperSuit's output."""

import numpy as np
import pytest

from swarm.env.core import SwarmEnv
from swarm.env.vector_env import vector_env

OPTIONS = {"robots": 4, "physics": "fast", "max_cycles": 6}


def plain(infos: list[dict]) -> list[dict]:
    """Infos with arrays as lists, to compare with ``==``."""
    return [{k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in info.items()} for info in infos]


def rollout(envs, steps: int, seed: int) -> list:
    """What ``envs`` returns over a reset and ``steps`` steps of random actions (seeded apart)."""
    rng = np.random.default_rng(seed)
    obs, infos = envs.reset(seed=seed)
    out = [(obs, plain(infos))]
    for _ in range(steps):
        actions = rng.uniform(-1.0, 1.0, (envs.num_envs, 2)).astype(np.float32)
        obs, rewards, terminations, truncations, infos = envs.step(actions)
        out.append((obs, rewards, terminations, truncations, plain(infos)))
    return out


def same(a: list, b: list) -> bool:
    return all(
        all(np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y for x, y in zip(p, q, strict=True))
        for p, q in zip(a, b, strict=True)
    )


def test_it_returns_what_supersuits_vector_env_returns_through_episode_ends():
    """Three copies of three agents, past two episode ends (each starts the next at once, its last
    observation in the infos): the same observations, rewards, flags and infos as SuperSuit's
    ``concat_vec_envs_v1`` of the same environment, and the same dtypes and shapes."""
    import supersuit  # here: pytest's collection trips on the module's lazy attributes

    ours = vector_env("wedge", copies=3, workers=2, **OPTIONS)
    theirs = supersuit.concat_vec_envs_v1(
        supersuit.pettingzoo_env_to_vec_env_v1(SwarmEnv("wedge", **OPTIONS)), 3, base_class="gymnasium"
    )
    try:
        assert ours.num_envs == theirs.num_envs == 9
        assert ours.observation_space == theirs.observation_space
        assert ours.action_space == theirs.action_space
        got, want = rollout(ours, 13, seed=4), rollout(theirs, 13, seed=4)
        assert same(got, want)
        ends = [bool(step[3].all()) for step in got[1:]]
        assert ends.count(True) == 2 and "terminal_observation" in got[6][4][0]
        assert [step[1].dtype for step in got[1:2]] == [np.float32] and got[1][2].dtype == np.uint8
    finally:
        ours.close()
        theirs.close()


def test_the_numbers_do_not_depend_on_how_many_workers_host_the_copies():
    one, three = (vector_env("wedge", copies=3, workers=w, **OPTIONS) for w in (1, 3))
    try:
        assert same(rollout(one, 4, seed=9), rollout(three, 4, seed=9))
        assert not same(rollout(one, 2, seed=9), rollout(three, 2, seed=10))
    finally:
        one.close()
        three.close()


def test_bad_arguments_and_bad_actions_are_errors_that_name_them_and_close_is_final():
    with pytest.raises(ValueError, match="copies"):
        vector_env("wedge", copies=0)
    with pytest.raises(ValueError, match="ticks"):
        vector_env("wedge", copies=1, ticks=0)
    with pytest.raises(ValueError, match="render_mode"):
        vector_env("wedge", copies=1, render_mode="rgb_array")
    envs = vector_env("wedge", copies=2, workers=2, **OPTIONS)
    workers = list(envs._workers)
    try:
        envs.reset(seed=0)
        assert envs.env_is_wrapped(object) == [False] * 6
        with pytest.raises(ValueError, match="6 rows of two finite numbers"):
            envs.step(np.zeros((5, 2)))
        with pytest.raises(ValueError, match="finite"):
            envs.step(np.full((6, 2), np.nan))
    finally:
        envs.close()
    envs.close()  # again: nothing
    assert not any(w.is_alive() for w in workers)
