"""Learning that works: the example's cross-entropy search beats the zero and random policies, and keeps."""

import importlib.util
import re
from pathlib import Path

import numpy as np
import pytest

from swarm.env.policy import LinearPolicy

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "train_cem.py"


def load_example():
    spec = importlib.util.spec_from_file_location("train_cem", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_a_tiny_cem_budget_beats_the_zero_and_random_policies():
    """20 short episodes (3 s each) of one follower; measured: −0.50 against −1.22 (zero), −0.95 (random).

    Everything is seeded, so this is a fixed computation, not a lucky draw; over
    search seeds 0–4 the same budget gave −0.36 to −0.74, so the margin asked
    (a fifth better than the better baseline: −0.76) holds for every one of them.
    (Three rounds instead of two gave −0.33 to −0.74: the best is met early.)
    """
    train = load_example()
    result = train.main(
        iterations=2,
        population=10,
        elite=3,
        steps=60,
        ticks=5,
        scenario="experiment1",
        seed=0,
        eval_seeds=(101,),
    )
    baseline = max(result["zero"], result["random"])
    assert result["cem"] > baseline + 0.2 * abs(baseline), result
    assert result["zero"] < result["random"] < 0  # standing still is the worst: the leader drives away


def test_the_search_reports_each_generation_and_its_saved_policy_acts_as_the_trained_one(tmp_path, capsys):
    """Two tiny rounds; the file holds the parameters exactly, so the actions are equal, not close."""
    train = load_example()
    env = train.make_env("experiment1", steps=10, ticks=5)
    try:
        policy, history = train.search(env, "experiment1", iterations=2, population=3, elite=1, seed=0)
        lines = capsys.readouterr().out.splitlines()
        assert [line.split(":")[0] for line in lines] == ["generation 1/2", "generation 2/2"]
        assert "mean return" in lines[0] and lines[-1].endswith(f"(best so far {max(history):.3f})")
        path = policy.save(tmp_path / "cem")
        assert path == tmp_path / "cem.npz"
        loaded = LinearPolicy.load(path)
        for name in ("weights", "bias", "reach"):
            np.testing.assert_array_equal(getattr(loaded, name), getattr(policy, name))
        assert (loaded.features, loaded.fields) == (train.FEATURES, policy.fields)
        obs, _ = env.reset(seed=7)
        seen = np.stack(list(obs.values()))
        box = np.random.Generator(np.random.PCG64(1)).uniform(-1, 1, (50, seen.shape[1])).astype(np.float32)
        for batch in (seen, box):
            np.testing.assert_array_equal(loaded(batch), policy(batch))
        # The comparison can tell policies apart: the zero policy acts otherwise on the same observations.
        zero = train.linear(np.zeros(2 * train.SIZE + 2), env, "experiment1")
        assert not np.array_equal(zero(box), policy(box))
        assert {a: v.tolist() for a, v in loaded.act(obs).items()} == {
            a: v.tolist() for a, v in policy.act(obs).items()
        }
        assert train.episode(env, loaded.act, 7) == train.episode(env, policy.act, 7)
    finally:
        env.close()
    assert loaded.options == {"scenario": "experiment1", **train.env_options(5)}


@pytest.mark.parametrize("physics", ["scenario", "fast"])
def test_a_saved_policy_replays_the_evaluation_it_was_saved_after(tmp_path, physics):
    """``--save`` then ``--play``: the file alone rebuilds the environment (its physics too) and earns
    the same return."""
    train = load_example()
    result = train.main(
        iterations=1,
        population=2,
        elite=1,
        steps=10,
        ticks=5 if physics == "scenario" else 1,
        scenario="experiment1",
        eval_seeds=(101,),
        save=tmp_path / "policy.npz",
        progress=False,
        physics=physics,
    )
    assert result["policy"] == str(tmp_path / "policy.npz")
    loaded = LinearPolicy.load(result["policy"])
    assert loaded.options["physics"] == physics and loaded.make_env().step_s == pytest.approx(
        0.05 if physics == "scenario" else 0.1
    )
    assert train.play(result["policy"], (101,), steps=10) == {"101": result["cem"]}


def test_a_policy_refuses_an_observation_laid_out_otherwise(tmp_path):
    train = load_example()
    env = train.make_env("experiment1", steps=5, ticks=5)
    try:
        policy = train.linear(np.ones(2 * train.SIZE + 2), env, "experiment1")
    finally:
        env.close()
    with pytest.raises(ValueError, match="reads observations of 41 values"):
        policy(np.zeros(40, dtype=np.float32))
    with pytest.raises(ValueError, match="window=4"):
        policy.make_env(window=4)


def _text(path):
    path.write_text("W = [[1, 0], [0, 1]]\n")


def _other_npz(path):
    np.savez(path, weights=np.eye(2))


def _npy(path):
    np.save(path, np.eye(2))


def _cut_short(path):
    policy = LinearPolicy(np.eye(2), np.zeros(2), np.ones(2), ("a", "b"), ("a", "b"))
    whole = policy.save(path.with_name("whole.npz")).read_bytes()
    path.write_bytes(whole[: len(whole) // 2])


@pytest.mark.parametrize("write", [_text, _other_npz, _npy, _cut_short], ids=lambda f: f.__name__.strip("_"))
def test_loading_a_file_that_is_not_a_policy_is_one_error_naming_it(tmp_path, write):
    path = tmp_path / "policy.npz"
    write(path)
    if not path.exists():  # np.save appends .npy
        path = path.with_name(path.name + ".npy")
    with pytest.raises(ValueError, match=f"^{re.escape(str(path))}: not a policy saved by LinearPolicy.save"):
        LinearPolicy.load(path)
