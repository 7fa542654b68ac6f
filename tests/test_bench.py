"""``swarm bench`` at tiny sizes: the numbers are printed and positive. Speed is never asserted."""

import argparse
import functools
import json
import time

import pytest

from swarm.bench import add_bench_commands
from swarm.bench.comms_bench import bench_comms
from swarm.bench.link import CommsPlan
from swarm.bench.sim_bench import scaled_scenario
from swarm.bench.startup_bench import format_startup, launch
from swarm.run.runner import Run
from swarm.scenario import spec as scenario


def bench(argv):
    """Parse ``argv`` as the ``swarm`` command would once cli.py registers the bench commands."""
    parser = argparse.ArgumentParser(prog="swarm")
    add_bench_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


@pytest.fixture
def short_codec_timing(monkeypatch):
    """The codec alone timed over 500 frames, not 5000: a third of a second less per run, and still
    a time per frame measured (what the tests check of it)."""
    from swarm.bench import comms_bench, streams

    monkeypatch.setattr(comms_bench, "codec_alone", functools.partial(streams.codec_alone, 500))


def test_comms_bench_prints_latency_and_throughput_of_both_streams(tmp_path, capsys, short_codec_timing):
    out = tmp_path / "comms.json"
    counts = ["--latency", "40", "--warmup", "5", "--messages", "200", "--raw-messages", "500"]
    assert bench(["bench", "comms", *counts, "--interval", "200", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "raw zenoh put → receive" in printed and "eight-star symbols" in printed
    result = json.loads(out.read_text())
    assert result["size_bytes"] == 56  # one 11-bit symbol: 36-byte header + 18 + 2
    for stream in ("raw", "symbols"):
        latency = result[stream]["latency"]
        assert latency["count"] == 40
        assert 0 < latency["median_us"] <= latency["p99_us"] <= latency["max_us"]
        assert result[stream]["throughput_msgs_per_s"] > 0
        assert result[stream]["leader_send_msgs_per_s"] > 0
    assert result["codec_alone"]["encode_us"] > 0 and result["codec_alone"]["decode_us"] > 0


def test_comms_bench_with_a_key_tags_every_frame(capsys, short_codec_timing):
    plan = CommsPlan(latency=5, warmup=0, messages=20, raw_messages=20, interval_us=100, key="k")
    result = bench_comms(plan)
    assert result["size_bytes"] == 56 + 16  # the HMAC tag
    assert result["symbols"]["latency"]["median_us"] > 0


def test_comms_bench_fails_instead_of_hanging_when_the_run_cannot_finish():
    began = time.monotonic()
    with pytest.raises(RuntimeError, match="leader process failed or the run timed out"):
        bench_comms(CommsPlan(latency=1, warmup=0, messages=2, raw_messages=2, timeout=0.01))
    assert time.monotonic() - began < 10


def test_sim_bench_prints_full_and_floor_rates_and_a_profile(tmp_path, capsys):
    out = tmp_path / "sim.json"
    argv = ["bench", "sim", "--sizes", "2,5", "--steps", "5", "--profile", "--profile-steps", "3"]
    assert bench([*argv, "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "floor steps/s" in printed and "profile at N=5" in printed and "runner.py" in printed
    result = json.loads(out.read_text())
    assert [r["n"] for r in result["sizes"]] == [2, 5]
    for r in result["sizes"]:
        assert r["warmup"] == 250  # the leader's 2 s at rest, and half a second of tracking
        for part in ("full", "floor"):
            assert r[part]["steps_per_s"] > 0 and r[part]["us_per_robot_step"] > 0
        assert r["gap"] > 0
        assert r["floor_in_lockstep"]  # the floor stepped the very bodies the full run did
        assert len(r["profile"]["top"]) == 10


def test_grown_scenarios_hold_n_robots_that_fit_and_keep_what_is_measured():
    base = scenario.load("wedge")
    for n in (1, 10, 100, 400):
        sc = scaled_scenario(base, n)
        assert sc.robot_count == n
        assert sc.comms.transport == "local" and not sc.leadership.enabled
        assert not (sc.output.log or sc.output.plot or sc.output.gif)
        assert sc.imu == base.imu and sc.estimator == base.estimator and sc.codec == base.codec
        run = Run(sc, "unused")  # the world refuses robots that overlap or stick out
        assert {r.kind for r in sc.expanded_robots()[1:]} <= {"diff", "ackermann"}
        run.close()
    assert len(scaled_scenario(base, 10).world.obstacles) == 2
    assert len(scaled_scenario(base, 400).world.obstacles) < 2  # the grid covers where they stood


def test_sim_bench_refuses_a_size_of_zero(capsys):
    with pytest.raises(SystemExit):
        bench(["bench", "sim", "--sizes", "0,10"])
    assert "at least 1 robot" in capsys.readouterr().err


def test_sim_bench_over_zenoh_and_its_growth_plot(tmp_path, capsys):
    out, plot = tmp_path / "sim.json", tmp_path / "growth.png"
    argv = ["bench", "sim", "--sizes", "2,4", "--zenoh-sizes", "3", "--steps", "5", "--warmup", "5"]
    # followers share a host only when none fuses a pose of its own (the odometry estimator's)
    argv += ["--set", "estimator.mode=fused"]
    assert bench([*argv, "--json", str(out), "--plot", str(plot)]) == 0
    assert "over Zenoh on loopback" in capsys.readouterr().out
    result = json.loads(out.read_text())
    own, hosted = result["zenoh"]
    assert (own["transport"], own["sessions"], own["hosted"]) == ("zenoh", 3, False)
    assert (hosted["sessions"], hosted["hosted"]) == (2, True)  # the leader's, and the followers' host
    assert all(r["floor_in_lockstep"] for r in result["zenoh"])
    assert plot.stat().st_size > 10_000


def test_startup_bench_times_a_launch_to_its_first_step_and_prints_cold_and_warm() -> None:
    marks = launch("experiment1", ("comms.transport=local",), kernel_cache=None)
    assert 0.0 < marks["imported"] < marks["built"] < marks["stepped"] < 120.0
    result = {"scenario": "experiment1", "overrides": [], "runs": 1, "python": "3.11", "cold": marks}
    text = format_startup({**result, "warm": marks})
    assert "to first step s" in text and f"{marks['stepped']:.2f}" in text


def test_env_bench_leaves_vmas_out_in_one_line_when_it_is_not_installed(monkeypatch):
    from swarm.bench import env_bench

    monkeypatch.setattr(env_bench, "vmas_module", lambda: None)
    result = env_bench.bench_env((3,), seconds=0.05, vmas_envs=(1, 4))
    assert result["vmas"] is None and result["sizes"][0]["vmas"] == []
    assert "VMAS not installed (pip install '.[vmas]'): left out" in env_bench.format_env(result)
    assert result["sizes"][0]["ticks"] == 10  # the headline at MPE's dt
