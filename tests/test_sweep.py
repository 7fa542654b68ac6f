"""Sweeps: the grid, validation before anything runs, the table, failures, resume, determinism, Dask.

One tiny sweep (experiment1 for 3 s, in-process bus, no log or plot per run,
2 gains × 2 seeds) is run once in parallel and reused; the other tests run
variations of it, so the file stays well under a minute on two cores.
"""

import contextlib
import csv
import json
import math
from dataclasses import replace

import pyarrow.parquet
import pytest

from swarm.cli.main import main
from swarm.experiments import sweep as sweeps
from swarm.experiments import sweepfile
from swarm.scenario.schema import ScenarioError

TINY = """
scenario = "experiment1"
seeds = 2
duration = 3.0

[grid]
"follower.gain" = [1.0, 1.5]

[set]
"comms.transport" = "local"
output = { log = false, plot = false }
"""


def write(path, text):
    path.write_text(text)
    return path


def metric_values(rows):
    """Every row without its wall time, as comparable text (NaN == NaN)."""
    return sorted(json.dumps({k: v for k, v in row.items() if k != "wall_s"}, sort_keys=True) for row in rows)


HEADLINE = ("summary.codec_rms_m", "summary.end_to_end_rms_m")
"""The module's sweep plots two of the four default headline metrics (half the matplotlib); that
they are among the defaults is checked in test_summary_plots_exist_for_the_headline_metrics."""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tiny")
    text = TINY.replace("duration = 3.0", f"duration = 3.0\nmetrics = {json.dumps(list(HEADLINE))}")
    sweep = sweepfile.load_sweep(write(folder / "tiny.toml", text))
    assert sweep.metrics == HEADLINE
    result = sweeps.run_sweep(sweep, folder / "out", workers=2)
    return sweep, folder, result


def no_replot(monkeypatch):
    """For a sweep of rows whose plots were drawn already (by the module's sweep, which
    test_summary_plots_exist_for_the_headline_metrics checks, or earlier in the test), or of some of
    those rows (an interrupted sweep's): the same rows make the same plots, and drawing them again
    costs a second of matplotlib."""
    from swarm.plots import sweeps as plots

    monkeypatch.setattr(plots, "plot_summary", lambda rows, sweep, folder: [])


@pytest.fixture
def same_plots(monkeypatch):
    no_replot(monkeypatch)


def test_the_grid_is_every_combination_times_every_seed(tmp_path):
    sweep = sweepfile.load_sweep(
        write(tmp_path / "s.toml", TINY.replace("seeds = 2", "seeds = 3\nseed = 10"))
    )
    assert sweep.axes == (("follower.gain", (1.0, 1.5)),)
    assert dict(sweep.fixed) == {"comms.transport": "local", "output.log": False, "output.plot": False}
    tasks = sweepfile.expand(sweep, tmp_path)
    assert [(t.params["follower.gain"], t.seed) for t in tasks] == [
        (g, s) for g in (1.0, 1.5) for s in (10, 11, 12)
    ]
    assert len({t.key for t in tasks}) == 6
    assert all(t.scenario.follower.gain == t.params["follower.gain"] for t in tasks)
    assert all(t.scenario.comms.transport == "local" and not t.scenario.output.log for t in tasks)
    # without a base seed, seed i is the scenario's own (experiment1: 1) plus i
    assert [t.seed for t in sweepfile.expand(replace(sweep, seed=None, seeds=2), tmp_path)][:2] == [1, 2]
    # the command line: several values sweep a key, one value fixes it
    more = sweepfile.amend(
        sweep, [sweepfile.parse_set("imu.rate_hz=10,20"), sweepfile.parse_set("imu.gyro=true")]
    )
    assert [k for k, _ in more.axes] == ["follower.gain", "imu.rate_hz"]
    assert dict(more.fixed)["imu.gyro"] is True
    assert len(sweepfile.expand(more, tmp_path)) == 12


def test_a_typo_names_the_key_and_nothing_runs(tmp_path):
    bad = sweepfile.load_sweep(write(tmp_path / "bad.toml", TINY.replace("follower.gain", "follower.gian")))
    with pytest.raises(ScenarioError, match=r"unknown key 'follower\.gian'"):
        sweeps.run_sweep(bad, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    with pytest.raises(ScenarioError, match=r"bad2\.toml: unknown key 'seedz'"):
        sweepfile.load_sweep(write(tmp_path / "bad2.toml", TINY.replace("seeds = 2", "seedz = 2")))
    with pytest.raises(ScenarioError, match=r"'grid\.follower\.gain' expected an array"):
        sweepfile.load_sweep(write(tmp_path / "bad3.toml", TINY.replace("[1.0, 1.5]", "1.0")))


def test_every_shipped_sweep_loads_and_expands(tmp_path):
    shipped = sweepfile.shipped_sweeps()
    assert {"handover_period", "imu_noise", "loss_keyframes", "star_directions"} <= set(shipped)
    for name in shipped:
        sweep = sweepfile.load_sweep(name)
        tasks = sweepfile.expand(sweep, tmp_path)
        assert len(tasks) == sweep.seeds * math.prod(len(v) for _, v in sweep.axes)
        assert all(t.scenario.comms.transport == "local" for t in tasks)


@pytest.mark.xdist_group("tiny_sweep")  # one worker builds the module\'s sweep once
def test_the_table_has_one_row_per_run_as_parquet_and_csv(tiny):
    _, folder, result = tiny
    assert len(result.ran) == 4 and not result.skipped and result.failed == 0
    table = pyarrow.parquet.read_table(folder / "out" / "results.parquet").to_pylist()
    with open(folder / "out" / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(table) == len(rows) == 4
    for name in ("key", "seed", "status", "error", "wall_s", "param.follower.gain"):
        assert name in table[0] and name in rows[0]
    assert {"metrics.summary.end_to_end_rms_m", "metrics.followers.robot_1.codec.rms_m"} <= set(table[0])
    assert sorted((r["param.follower.gain"], r["seed"]) for r in table) == [
        (1.0, 1),
        (1.0, 2),
        (1.5, 1),
        (1.5, 2),
    ]
    assert all(r["status"] == "finished" and r["wall_s"] > 0 and r["error"] == "" for r in table)
    assert json.loads(table[0]["metrics.collisions_per_robot.wall"]) == [0, 0]  # lists are JSON text
    assert [r["key"] for r in rows] == [r["key"] for r in table]
    assert float(rows[0]["metrics.summary.codec_rms_m"]) == pytest.approx(
        table[0]["metrics.summary.codec_rms_m"]
    )


@pytest.mark.xdist_group("tiny_sweep")  # one worker builds the module\'s sweep once
def test_summary_plots_exist_for_the_headline_metrics(tiny):
    from swarm.plots.sweeps import headline

    sweep, folder, result = tiny
    names = {p.name for p in result.plots}
    assert names == {f"{metric}.png" for metric in HEADLINE}  # the sweep's own metrics, and only those
    assert all((folder / "out" / "plots" / n).stat().st_size > 10_000 for n in names)
    # a sweep that names none plots the defaults, these two among them
    assert set(HEADLINE) <= set(headline(list(result.rows), replace(sweep, metrics=())))


@pytest.mark.slow
def test_a_failing_run_is_recorded_and_the_sweep_goes_on(tmp_path, monkeypatch):
    # the fused estimator needs the gyro: with imu.gyro = false that run raises in its first IMU sample
    text = TINY.replace('"follower.gain" = [1.0, 1.5]', '"imu.gyro" = [false, true]').replace(
        "seeds = 2", "seeds = 1"
    )
    result = sweeps.run_sweep(sweepfile.load_sweep(write(tmp_path / "f.toml", text)), tmp_path / "out")
    failed, ok = sorted(result.rows, key=lambda r: r["param.imu.gyro"])
    assert failed["status"] == "failed" and "gyro" in failed["error"] and "\n" not in failed["error"]
    assert ok["status"] == "finished" and ok["metrics.summary.end_to_end_rms_m"] > 0
    table = pyarrow.parquet.read_table(tmp_path / "out" / "results.parquet").to_pylist()
    assert sorted(r["status"] for r in table) == ["failed", "finished"]
    no_replot(monkeypatch)  # the failed run fails again: the same rows
    again = sweeps.run_sweep(sweepfile.load_sweep(tmp_path / "f.toml"), tmp_path / "out", retry_failed=True)
    assert again.ran == (failed["key"],)


@pytest.mark.xdist_group("tiny_sweep")  # one worker builds the module\'s sweep once
def test_a_rerun_runs_nothing_new_and_a_deleted_row_runs_again(tiny, same_plots):
    sweep, folder, first = tiny
    again = sweeps.run_sweep(sweep, folder / "out", workers=2)
    assert again.ran == () and len(again.skipped) == 4
    gone = first.rows[2]["key"]
    (folder / "out" / "runs" / gone / "row.json").unlink()
    # in this process: which runs a sweep skips does not depend on where they run, and a pool of
    # one spawned worker would cost a fresh interpreter's imports for one 0.1 s run
    third = sweeps.run_sweep(sweep, folder / "out", workers=1)
    assert third.ran == (gone,)
    assert metric_values(third.rows) == metric_values(first.rows)


@pytest.mark.slow
@pytest.mark.xdist_group("tiny_sweep")  # one worker builds the module\'s sweep once
def test_an_interrupted_sweep_keeps_its_rows_and_resumes(tiny, tmp_path, monkeypatch, same_plots):
    sweep, _, full = tiny
    real, calls = sweeps.run_one, []

    def interrupted_after_two(task):
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append(task.key)
        return real(task)

    monkeypatch.setattr(sweeps, "run_one", interrupted_after_two)
    stopped = sweeps.run_sweep(sweep, tmp_path, workers=1)
    assert stopped.interrupted and len(stopped.rows) == 2 and tuple(calls) == stopped.ran
    monkeypatch.setattr(sweeps, "run_one", real)
    resumed = sweeps.run_sweep(sweep, tmp_path, workers=1)
    assert not resumed.interrupted and set(resumed.skipped) == set(calls) and len(resumed.ran) == 2
    # in-process and resumed, or in two worker processes at once: the same numbers
    assert metric_values(resumed.rows) == metric_values(full.rows)


@pytest.mark.xdist_group("tiny_sweep")  # one worker builds the module\'s sweep once
def test_a_sweep_of_a_subset_then_the_whole_runs_only_what_is_new(tiny, tmp_path, same_plots):
    sweep, _, _ = tiny
    half = replace(sweep, axes=(("follower.gain", (1.5,)),))
    assert len(sweeps.run_sweep(half, tmp_path, workers=1).ran) == 2
    whole = sweeps.run_sweep(sweep, tmp_path, workers=1)
    assert sorted(r["param.follower.gain"] for r in whole.rows if r["key"] in whole.ran) == [1.0, 1.0]


@pytest.mark.slow
@pytest.mark.xdist_group("tiny_sweep")  # one worker builds the module\'s sweep once
def test_a_dask_cluster_gives_the_same_rows_as_local_workers(tiny, tmp_path, same_plots):
    from distributed import LocalCluster

    sweep, _, local = tiny
    # One worker process: a cluster all the same (tasks pickled to another process), one start-up less
    with LocalCluster(n_workers=1, processes=True, threads_per_worker=1, dashboard_address=None) as cluster:
        result = sweeps.run_sweep(sweep, tmp_path, scheduler=cluster.scheduler_address)
    assert len(result.ran) == 4
    assert metric_values(result.rows) == metric_values(local.rows)
    assert (tmp_path / "results.parquet").is_file()


@pytest.mark.xdist_group("tiny_sweep")  # one worker builds the module\'s sweep once
def test_the_command_line(tiny, tmp_path, capsys, same_plots):
    _, folder, _ = tiny
    out = str(folder / "out")
    assert main(["sweep", str(folder / "tiny.toml"), "--out", out, "--quiet"]) == 0
    assert "0 ran now, 4 already done" in capsys.readouterr().out
    bad = [
        (["experiment1", "--set", "follower.gian=1,2"], "follower.gian"),
        (["experiment1", "--set", "follower.gain"], "KEY=VALUE"),
        (["experiment1", "--set", "follower.gain=1,1"], "twice"),
        (["experiment1", "--seeds", "0"], "seeds"),
        (["experiment1", "--workers", "0"], "workers"),
        (["no_such_thing"], "no_such_thing"),
    ]
    for args, words in bad:
        assert main(["sweep", *args, "--out", str(tmp_path / "never"), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("swarm sweep: error: ") and words in err and err.count("\n") == 1, err
    assert not (tmp_path / "never").exists()


def test_two_sweeps_of_one_scenario_keep_both_tables(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # the default folders are under out/sweeps of the working directory
    common = ["experiment1", "--duration", "2.5", "--workers", "1", "--quiet"]
    common += ["--set", "comms.transport=local", "--set", "output.log=false", "--set", "output.plot=false"]
    folders = []
    for key in ("follower.gain=1.5", "imu.rate_hz=20"):
        assert main(["sweep", *common, "--set", key]) == 0
        last = capsys.readouterr().out.splitlines()[-1]
        folders.append(tmp_path / last.rsplit(" in ", 1)[1])
    gain, rate = folders
    assert gain != rate and gain.parent == rate.parent == tmp_path / "out" / "sweeps"
    assert gain.name.startswith("experiment1-") and rate.name.startswith("experiment1-")
    with open(gain / "results.csv") as fh:
        assert [row["seed"] for row in csv.DictReader(fh)] == ["1"]
    one, other = (pyarrow.parquet.read_table(f / "results.parquet").to_pylist() for f in folders)
    assert one[0]["key"] != other[0]["key"]
    # the same sweep again finds its own folder and resumes; another told to use that folder is refused
    assert main(["sweep", *common, "--set", "follower.gain=1.5"]) == 0
    assert "0 ran now, 1 already done" in capsys.readouterr().out
    assert main(["sweep", *common, "--set", "follower.gain=2", "--out", str(gain)]) == 2
    err = capsys.readouterr().err
    assert "holds another sweep's table" in err and "--out" in err and err.count("\n") == 1
    assert pyarrow.parquet.read_table(gain / "results.parquet").to_pylist() == one


@pytest.mark.xdist_group("tiny_sweep")  # one worker builds the module\'s sweep once
def test_a_folder_refuses_a_sweep_that_would_drop_rows_of_its_table(tiny):
    sweep, folder, _ = tiny
    other = replace(sweep, axes=(("follower.gain", (1.0,)),))  # half the runs: the table would lose rows
    with pytest.raises(ScenarioError, match=r"holds another sweep's table \(2/4 of its rows"):
        sweeps.run_sweep(other, folder / "out")


def test_a_run_no_longer_than_the_warmup_stops_the_sweep_before_it_starts(tmp_path):
    short = sweepfile.load_sweep(
        write(tmp_path / "short.toml", TINY.replace("duration = 3.0", "duration = 2.0"))
    )
    with pytest.raises(ScenarioError, match=r"sweep short: .*a run of 2 s does not outlast leader\.warmup"):
        sweeps.run_sweep(short, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_the_legend_shows_each_band_in_the_colour_it_is_drawn():
    from matplotlib.colors import to_rgba
    from matplotlib.figure import Figure

    from swarm.plots.sweeps import _panel

    rows = [
        {"status": "finished", "param.a": a, "param.b": b, "metrics.m": a + b + 0.1 * seed}
        for a in (1, 2, 3)
        for b in (0, 1)
        for seed in range(3)
    ]
    ax = Figure().subplots()
    _panel(ax, rows, "m", "a", (1, 2, 3), ["b"])
    legend = ax.get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["b=0", "b=1"]
    assert "25–75 %" in legend.get_title().get_text()
    bands = [tuple(c.get_facecolor()[0]) for c in ax.collections]
    patches = [tuple(h.get_facecolor()) for h in legend.legend_handles]
    assert patches == bands and bands[0] != bands[1]
    assert all(band[:3] == to_rgba(f"C{i}")[:3] for i, band in enumerate(bands))


def test_workers_end_when_their_sweep_is_killed(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    psutil = pytest.importorskip("psutil")
    out = tmp_path / "out"
    # one run, so a pool of one spawned worker: every worker of a pool starts as this one does (the
    # pool's initializer), and a second would cost another fresh interpreter's imports
    command = ["sweep", "experiment1", "--set", "follower.gain=1.5", "--workers", "2", "--quiet"]
    command += ["--set", "comms.transport=local", "--set", "output.log=false", "--set", "output.plot=false"]
    sweep = subprocess.Popen(
        [sys.executable, "-m", "swarm.cli.main", *command, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    children = []
    try:
        deadline = time.monotonic() + 30
        while not list((out / "runs").glob("*")):  # the worker inside its run (75 s)
            assert sweep.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        children = psutil.Process(sweep.pid).children(recursive=True)  # it, and the resource tracker
        assert children
        os.kill(sweep.pid, signal.SIGKILL)
        sweep.wait(timeout=5)

        def running(process):
            try:  # a zombie has ended: init reaps the orphans of the killed sweep when it gets to it
                return process.status() != psutil.STATUS_ZOMBIE  # (here after up to a second)
            except psutil.NoSuchProcess:
                return False

        deadline = time.monotonic() + 5
        while any(map(running, children)) and time.monotonic() < deadline:
            time.sleep(0.02)
        alive = [p for p in children if running(p)]
        assert not alive, [p.cmdline() for p in alive]
    finally:
        sweep.kill()
        for child in children:  # only what this test started
            with contextlib.suppress(psutil.NoSuchProcess):
                child.kill()
