"""Whole runs: outputs, determinism, the log, replay, interruption, and frame independence."""

import hashlib
import json
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from PIL import Image

from swarm.cli.main import main
from swarm.log.runlog import read_log
from swarm.run.runner import Run, execute
from swarm.scenario import spec as scenario


def quick(name, tmp_path, *overrides, duration=8.0):
    sc = scenario.load(name, list(overrides))
    run = Run(sc, tmp_path / name, duration=duration)
    return run, execute(run, progress=False)


def fingerprint(run):
    t, poses, estimate = run.trace.arrays()
    digest = hashlib.sha256()
    for array in (t, poses, estimate, *[np.array(b.reference) for b in run.followers]):
        digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


@pytest.fixture(scope="module")
def experiment1(tmp_path_factory):
    """experiment1's default 8 s run, made once for the tests that only read it: run, metrics, folder."""
    folder = tmp_path_factory.mktemp("shared")
    return (*quick("experiment1", folder), folder / "experiment1")


SHARED = pytest.mark.xdist_group("experiment1_run")  # one worker makes the module's run once


@SHARED
@pytest.mark.parametrize("name", ["experiment1", "wedge"])
def test_a_run_writes_metrics_plot_and_log(name, tmp_path, request):
    if name == "experiment1":
        run, metrics, out = request.getfixturevalue("experiment1")
    else:
        run, metrics = quick(name, tmp_path)
        out = tmp_path / name
    assert json.loads((out / "metrics.json").read_text()) == json.loads(json.dumps(metrics))
    assert (out / "trajectory.png").stat().st_size > 10_000
    followers = metrics["followers"]
    assert len(followers) == run.n - 1
    for f in followers.values():
        assert f["samples"] >= 70  # 10 Hz for 8 s, less the first tick
        for part in ("codec", "estimation", "tracking", "end_to_end"):
            assert np.isfinite(f[part]["rms_m"]) and f[part]["max_m"] >= f[part]["rms_m"]
    assert set(metrics["collisions"]) == {"robot", "wall", "obstacle"}


@pytest.mark.slow
@SHARED
def test_same_seed_same_run_and_another_seed_another(tmp_path, experiment1):
    a, _, a_out = experiment1
    quiet = ["output.log=false", "output.plot=false"]  # b and c are fingerprinted, b's metrics.json read
    b, _ = quick("experiment1", tmp_path / "b", *quiet)  # (the log and the plot change no number)
    c = Run(scenario.load("experiment1", quiet), tmp_path / "c", seed=99, duration=8.0)
    execute(c, progress=False)
    assert fingerprint(a) == fingerprint(b)
    assert fingerprint(a) != fingerprint(c)
    ma = json.loads((a_out / "metrics.json").read_text())
    mb = json.loads((tmp_path / "b" / "experiment1" / "metrics.json").read_text())
    assert ma == mb


@pytest.mark.slow
def test_noiseless_pipeline_is_centimetre_accurate(tmp_path):
    # over the in-process bus (the same run as over Zenoh, tests/test_transports.py), and only the
    # metrics written: the log and the plot are other tests' business
    quiet = ["comms.transport=local", "output.log=false", "output.plot=false"]
    _, metrics = quick("experiment1", tmp_path, "imu.preset=noiseless", *quiet, duration=30.0)
    f = metrics["followers"]["robot_1"]
    assert f["codec"]["rms_m"] < 0.03
    assert f["estimation"]["rms_m"] < 0.05
    assert f["end_to_end"]["rms_m"] < 0.15


@pytest.mark.slow
def test_the_follower_does_not_need_to_know_where_the_leader_starts(tmp_path):
    """Leader ahead, behind or beside the follower: the follower replays the same path just as well."""
    errors = []
    for leader in ("[18.0, 10.0, 0.0]", "[12.0, 10.0, 0.0]", "[15.0, 13.0, 0.0]"):
        robots = f"robots=[{{kind='diff', start={leader}}}, {{kind='diff', start=[15.0, 10.0, 0.0]}}]"
        motion = "leader.motion={kind='scripted', segments=[[0.0, 6.0, 0.4, 0.2], [6.0, 10.0, 0.4, -0.3]]}"
        local = ["imu.preset=noiseless", "comms.transport=local", "output.log=false", "output.plot=false"]
        sc = scenario.load("experiment1", [*local, "formation.frame=start", robots, motion])
        run = Run(sc, tmp_path / leader, duration=12.0)
        errors.append(execute(run, progress=False)["followers"]["robot_1"]["end_to_end"]["rms_m"])
    assert max(errors) - min(errors) < 0.01
    assert max(errors) < 0.1


@SHARED
def test_the_log_has_the_listed_channels_and_replays(tmp_path, capsys, experiment1):
    log = experiment1[2] / "run.mcap"
    with open(log, "rb") as fh:
        summary = make_reader(fh).get_summary()
    topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert topics["/tf"] == "foxglove.FrameTransforms"
    assert topics["/scene"] == "foxglove.SceneUpdate"
    assert topics["/log"] == "foxglove.Log"
    assert topics["/reference/robot_1"] == "foxglove.PosesInFrame"
    for topic in ("/poses", "/imu", "/symbols", "/commands", "/events", "/robots", "/metrics"):
        assert topic in topics
    record = read_log(log)
    assert record.metrics()["status"] == "complete"
    assert any(e["kind"] == "leader" for e in record.events())
    assert main(["replay", str(log), "--out", str(tmp_path / "replay")]) == 0
    assert (tmp_path / "replay" / "trajectory.replayed.png").stat().st_size > 10_000


def test_gif_on_request(tmp_path):
    sc = scenario.load("experiment1", ["output.log=false", "output.plot=false"])
    run = Run(sc, tmp_path / "g", duration=3.0)
    execute(run, progress=False, gif=True)
    gif = Image.open(tmp_path / "g" / "run.gif")
    assert gif.format == "GIF" and gif.size == (500, 500)
    assert gif.n_frames == len(run.trace.t)  # the leader's samples are 10 Hz, the GIF's rate


def test_the_gif_frames_the_swarm_and_rings_the_leader_of_the_moment():
    from swarm.plots.figures import swarm_extent

    (x0, x1), (y0, y1) = swarm_extent(np.array([[[1.0, 1.0, 0], [3.0, 2.0, 0]]]), (100.0, 100.0), 0.5)
    assert (x0, x1, y1 - y0) == (0.5, 3.5, 3.0)  # square, round where the swarm went, not the arena
    (x0, _), (_, y1) = swarm_extent(np.array([[[0.0, 9.8, 0]]]), (10.0, 10.0), 2.0)
    assert x0 >= -0.5 and y1 <= 10.5  # never past the walls' margin


@pytest.mark.slow
@pytest.mark.xdist_group("realtime")  # forked from the fork server that worker keeps (tests/conftest.py)
def test_ctrl_c_leaves_a_readable_log_and_partial_metrics(tmp_path, forked):
    out = tmp_path / "interrupted"
    errors = tmp_path / "stderr"
    args = ["run", "experiment1", "--out", str(out), "--duration", "600", "--quiet"]
    proc = forked(tmp_path / "stdout", args, errors=errors, entry="swarm.cli.main")
    try:
        log = out / "run.mcap"
        deadline = time.monotonic() + 60
        # 20 kB: some 4 s simulated, a few flushed chunks (the log flushes every simulated second)
        while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 20_000):
            assert proc.poll() is None, errors.read_text()
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    finally:
        proc.kill()
    err = errors.read_text()
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and 0 < metrics["simulated_s"] < 600
    record = read_log(log)
    t, _ = record.poses()
    assert len(t) > 10 and record.metrics()["status"] == "interrupted"
    assert (out / "trajectory.png").exists()


@pytest.mark.slow
def test_run_command_end_to_end(tmp_path, capsys):
    assert main(["run", "experiment2", "--duration", "5", "--quiet", "--out", str(tmp_path / "e2")]) == 0
    assert "end-to-end RMS" in capsys.readouterr().out
    out = tmp_path / "local"  # only its metrics.json is read: no log or plot (they change no number)
    local = ["--transport", "local", "--set", "output.log=false", "--set", "output.plot=false"]
    assert main(["run", "experiment2", "--duration", "5", "--quiet", *local, "--out", str(out)]) == 0
    assert json.loads((out / "metrics.json").read_text()) == json.loads(
        (tmp_path / "e2" / "metrics.json").read_text()
    )
    assert main(["run", "nosuch"]) == 2
    assert "no such scenario" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("name", "sets"),
    [
        ("wedge", ["estimator.mode=fused"]),
        ("wedge", []),
        ("wedge", ["follower.correction=range_bearing"]),
        ("experiment2", []),
    ],
    ids=["wedge-imu-only", "wedge-shipped", "wedge-correction", "experiment2-shipped"],
)
def test_hosted_followers_equal_a_brain_each(name: str, sets: list[str]) -> None:
    """Followers sharing one host and one decoded stream do exactly what a brain each does, and so
    do their own poses when they fuse their wheels with their gyros (one bank for all of them,
    agents.estimator.OwnPoses), sightings placed by those poses included. experiment2's person has
    no wheels (a brain of its own); its car is hosted."""
    sc = scenario.load(name, ["comms.transport=local", *sets])
    runs = [Run(sc, Path("unused"), duration=8.0, host_followers=hosted) for hosted in (True, False)]
    try:
        assert runs[0].flock is not None and runs[1].flock is None
        assert sorted(runs[0].agents) == [runs[0].lead]
        for _ in range(800):
            for run in runs:
                run.step()
            assert np.array_equal(runs[0].own_poses(), runs[1].own_poses())
        assert np.array_equal(runs[0].world.pose, runs[1].world.pose)
        shared, own = (r.metrics("complete")["followers"] for r in runs)
        assert shared == own
        if sc.estimator.mode == "odometry":  # what they track from is what they fused, not the wheels
            followers = [i for i in range(run.n) if i != run.lead]
            assert not np.array_equal(runs[0].own_poses()[followers], runs[0].odometry.poses()[followers])
    finally:
        for run in runs:
            run.close()


@pytest.mark.slow
@pytest.mark.parametrize(
    "brains",
    [[], ["odometry.preset=perfect", "estimator.mode=fused", "follower.correction=none"]],
    ids=["shipped", "idle-between-heartbeats"],
)
def test_hosted_followers_through_handovers_and_a_crash_equal_a_brain_each(brains: list[str]) -> None:
    """With leadership, robots that start following together share a flock, and their electors one
    connection, each woken only when it has work (agents.hosting): the same run, event for event.

    Brains that use only the odometry of their IMU samples skip whole cycles between heartbeats."""
    # relay's events brought forward, so that 9 s hold them all (45 s as shipped)
    soon = ["leadership.rotate_every=3.5", "leadership.crashes=[{t = 6.0, robot = -1, restart = 2.0}]"]
    sc = scenario.load("relay", ["comms.transport=local", *soon, *brains])
    runs = [Run(sc, Path("unused"), duration=9.0, host_followers=hosted) for hosted in (True, False)]
    try:
        assert runs[0].host is not None and runs[1].host is None
        events: list[list[dict]] = [[], []]
        for _ in range(900):  # the handover at 4.1 s, the leader's crash at 6 s, its reboot at 8 s
            for run, seen in zip(runs, events, strict=True):
                run.step()
                seen += run.events
        assert events[0] == events[1] and any(e["kind"] == "vote" for e in events[0])
        assert np.array_equal(runs[0].world.pose, runs[1].world.pose)
        shared, own = (r.metrics("complete")["leadership"] for r in runs)
        assert shared == own and len(shared["handovers"]) == 2
        flocks = {id(a.follower.flock) for a in runs[0].agents.values() if a.follower is not None}
        assert len(flocks) < sum(a.follower is not None for a in runs[0].agents.values())  # shared
    finally:
        for run in runs:
            run.close()


def test_follower_brains_list_every_follower_once_hosted_or_not() -> None:
    """One entry per brain: a hosted flock with all its rows, or a robot's own flock of one; no leader."""
    for hosted in (True, False):
        sc = scenario.load("wedge", ["comms.transport=local", "estimator.mode=fused"])  # hosted: no fusing
        run = Run(sc, Path("unused"), host_followers=hosted)
        try:
            brains = run.follower_brains()
            robots = np.concatenate([np.arange(run.n)[view.robots] for view in brains])
            assert sorted(robots.tolist()) == [i for i in range(run.n) if i != run.lead]
            assert len(brains) == (1 if hosted else run.n - 1)
            for view in brains:
                assert (
                    list(np.asarray(view.brain.robots)[view.rows]) == np.arange(run.n)[view.robots].tolist()
                )
        finally:
            run.close()
