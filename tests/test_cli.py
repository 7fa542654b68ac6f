"""The swarm command: reconstruct, pattern, reproduce, and what bad input gets."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm.cli.main import main

DATA = Path(__file__).parent / "data"


def read_csv(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_reconstruct_a_real_imu_logger_export(tmp_path):
    out, plot = tmp_path / "path.csv", tmp_path / "path.png"
    log = str(DATA / "mpu6050_logger.csv")
    assert main(["reconstruct", log, "--out", str(out), "--plot", str(plot)]) == 0
    rows = read_csv(out)
    assert len(rows) == 45
    assert {"t", "x", "y", "symbol", "magnitude"} <= set(rows[0])
    x = np.array([float(r["x"]) for r in rows])
    # 1.5 s at about 0.6 m/s² from rest: about 0.6 m forward, then it keeps rolling
    assert x[15] == pytest.approx(0.6 * 1.5**2 / 2, rel=0.25)
    assert np.all(np.diff(x) >= -1e-9)
    assert plot.stat().st_size > 10_000


def test_reconstruct_a_pattern_round_trip(tmp_path):
    csv_path = tmp_path / "spiral.csv"
    assert main(["pattern", "spiral", "--samples", "400", "--out", str(csv_path)]) == 0
    rows = read_csv(csv_path)
    v0 = f"{rows[0]['vx']},{rows[0]['vy']}"
    out = tmp_path / "rec.csv"
    assert main(["reconstruct", str(csv_path), "--v0", v0, "--out", str(out)]) == 0
    truth = np.array([[float(r["x"]), float(r["y"])] for r in rows])
    got = np.array([[float(r["x"]), float(r["y"])] for r in read_csv(out)])
    assert np.abs(got - truth).max() < 0.02 * np.ptp(truth)


def test_reconstruct_paper_method_writes_unitless_points(tmp_path):
    out = tmp_path / "paper.csv"
    log = str(DATA / "mpu6050_logger.csv")
    assert main(["reconstruct", log, "--method", "paper", "--out", str(out)]) == 0
    xy = np.array([[float(r["x"]), float(r["y"])] for r in read_csv(out)])
    assert np.abs(xy).max() == pytest.approx(1.0)


BAD_INPUTS = {
    "missing column": ("t,ax\n0,1\n0.1,1\n", "missing column 'ay'"),
    "non-numeric": ("t,ax,ay\n0,1,2\n0.1,abc,2\n", "line 3: column 'ax' is not a number: 'abc'"),
    "t not increasing": ("t,ax,ay\n0,1,2\n0.1,1,2\n0.1,1,2\n", "line 4: t does not increase"),
    "NaN": ("t,ax,ay\n0,1,2\n0.1,1,nan\n", "line 3: column 'ay' is nan"),
    "empty": ("", "empty file"),
    "header only": ("t,ax,ay\n", "0 data rows"),
    "short row": ("t,ax,ay\n0,1\n", "line 2: 2 cells"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_gets_one_line_naming_the_file(case, tmp_path, capsys):
    text, expected = BAD_INPUTS[case]
    path = tmp_path / "bad.csv"
    path.write_text(text)
    assert main(["reconstruct", str(path), "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert str(path) in err and expected in err
    assert not (tmp_path / "o.csv").exists()


def test_missing_file(tmp_path, capsys):
    assert main(["reconstruct", str(tmp_path / "nope.csv")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_console_script_reports_without_a_traceback(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,ax,ay\n0,1,2\n0.1,x,2\n")
    proc = subprocess.run(
        [sys.executable, "-m", "swarm.cli.main", "reconstruct", str(bad)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().endswith("column 'ax' is not a number: 'x'")


def test_reproduce_at_reduced_size(tmp_path, capsys, monkeypatch):
    from swarm.paper import reproduce
    from swarm.plots.figures import plot_reproduction_grid

    # The README's grid of all four patterns repeats the four figures below, each drawn by the same
    # draw_reproduction_row; drawn with its first row only, it costs 0.6 s of matplotlib, not 2.5 s.
    grid = []

    def first_row_of_the_grid(rows, out):
        grid.extend(row["name"] for row in rows)
        plot_reproduction_grid(rows[:1], out)

    monkeypatch.setattr(reproduce, "plot_reproduction_grid", first_row_of_the_grid)
    assert main(["reproduce", "--out", str(tmp_path), "--scale", "0.2"]) == 0
    report = json.loads((tmp_path / "reproduce.json").read_text())
    assert set(report["patterns"]) == {"pinwheel", "spiral", "open", "love"}
    for name, entry in report["patterns"].items():
        methods = entry["methods"]
        ours, paper = methods["shaped"], methods["paper"]
        for axis in "xy":
            assert ours[f"deviation_{axis}"] < paper[f"deviation_{axis}"] / 5, name
        # Algorithm 1 is much closer to the velocity curve than to the path it is said to draw
        assert methods["paper↔velocity"]["frechet"] < paper["frechet"], name
        assert (tmp_path / f"reproduce_{name}.png").exists()
    assert grid == list(report["patterns"]) and (tmp_path / "reproduce.png").stat().st_size > 10_000
    assert "beats paper" in capsys.readouterr().out


def test_a_run_no_longer_than_the_warmup_is_refused_on_one_line(tmp_path, capsys):
    out = tmp_path / "short"
    assert main(["run", "experiment1", "--duration", "2", "--transport", "local", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("swarm run: error: ") and err.count("\n") == 1
    assert "a run of 2 s does not outlast leader.warmup (2 s" in err
    assert not out.exists()  # refused before anything ran: no metrics.json of zeros


def test_a_pace_without_a_live_view_is_refused_on_one_line(tmp_path, capsys):
    out = tmp_path / "paced"
    assert main(["run", "experiment1", "--speed", "2", "--transport", "local", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("swarm run: error: --speed paces a run watched with --live")
    assert err.count("\n") == 1
    assert not out.exists()


def test_a_run_says_what_it_wrote_and_counts_its_followers(tmp_path, capsys):
    out = tmp_path / "run"
    quiet = ["--set", "output.log=false", "--transport", "local", "--quiet"]
    assert main(["run", "experiment1", "--duration", "2.5", "--gif", "--out", str(out), *quiet]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("experiment1: 1 follower, end-to-end RMS")
    assert lines[1] == f"wrote {out}/metrics.json, events.jsonl, trajectory.png, run.gif"
    assert all(
        (out / name).is_file() for name in ("metrics.json", "events.jsonl", "trajectory.png", "run.gif")
    )
    assert not (out / "run.mcap").exists()


@pytest.mark.xdist_group("realtime")  # forked from the fork server that worker keeps (tests/conftest.py)
def test_sigterm_ends_a_run_like_ctrl_c_keeping_its_metrics_and_plot(tmp_path, forked):
    import signal
    import time

    out = tmp_path / "run"
    command = ["run", "experiment1", "--transport", "local", "--set", "output.log=false", "--quiet"]
    errors = tmp_path / "stderr"
    proc = forked(tmp_path / "stdout", [*command, "--out", str(out)], errors=errors, entry="swarm.cli.main")
    try:
        deadline = time.monotonic() + 30
        while not (out / "events.jsonl").exists():  # execute opens it just before its loop
            assert proc.poll() is None and time.monotonic() < deadline, errors.read_text()
            time.sleep(0.05)
        time.sleep(0.25)  # into the loop (a few simulated seconds), far from the end of a 75 s scenario
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    finally:
        proc.kill()
    err = errors.read_text()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and f"interrupted: partial metrics, plot and log in {out}" in err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and 0 < metrics["simulated_s"] < 75
    assert (out / "trajectory.png").stat().st_size > 10_000


def test_a_world_that_no_agent_joined_fails_on_one_line(tmp_path, capsys):
    from comms.zenoh_config import free_port

    args = ["world", "experiment1", "--listen", f"tcp/127.0.0.1:{free_port()}", "--wait", "0"]
    args += [
        "--duration",
        "0.2",
        "--status-every",
        "0",
        "--out",
        str(tmp_path / "w"),
        "--set",
        'comms.key="k"',
    ]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert err.startswith("swarm world: error: no agent connected") and err.count("\n") == 1, err
    assert json.loads((tmp_path / "w" / "metrics.json").read_text())["status"] == "complete"


def test_a_first_compile_is_said_once_and_a_compiled_kernel_says_nothing():
    """What a fresh install's first run prints while numba compiles (some 20 s before anything moves),
    once however many kernels compile; a kernel compiled already (or loaded from the cache) says nothing."""
    import io

    import numba
    from numba.core import event

    from swarm.cli.notices import COMPILING, compile_notice

    said = io.StringIO()
    with event.install_listener("numba:compile", compile_notice(said)):

        @numba.njit
        def once(x):
            return x + 1

        @numba.njit
        def twice(x):
            return x * 2

        assert once(1) == 2 and twice(2) == 4  # two compiles
        assert once(3) == 4  # compiled already
    assert said.getvalue() == COMPILING + "\n"
    closed = io.StringIO()
    closed.close()
    with event.install_listener("numba:compile", compile_notice(closed)):  # never stops a compile

        @numba.njit
        def thrice(x):
            return x * 3

        assert thrice(2) == 6


def test_swarm_run_says_when_it_compiles_unless_quiet(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr("swarm.cli.main.say_when_compiling", lambda: calls.append(True))
    args = ["run", "experiment1", "--duration", "2.1", "--transport", "local", "--out", str(tmp_path)]
    assert main([*args, "--quiet", "--set", "output.plot=false", "--set", "output.log=false"]) == 0
    assert calls == []
    assert main([*args, "--set", "output.plot=false", "--set", "output.log=false"]) == 0
    assert calls == [True]
