"""Robots in their own processes: a real-time world and one agent process per robot, over Zenoh.

Every process is real, on loopback with an explicit free port: the follower test's world and
follower's agent are ``python -m swarm.cli.procs`` (the very commands ``swarm world`` and ``swarm
agent``), the other processes are forked from a warm interpreter to run the same ``main``
(tests/conftest.py: two seconds of start-up less, each). Nothing sleeps and hopes: the tests poll
the world's status lines and the processes' exits with deadlines. The world keeps to the wall clock, so each
run takes its simulated duration over its speed, plus start-up: most run at ``SPEED`` (the
agents keep up at twice real time on two cores, measured; their brains run on the simulated
time their frames carry), the follower and Ctrl-C tests at real time.
"""

import json
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from comms.zenoh_config import free_port
from swarm.log.runlog import read_log
from swarm.procs.protocol import Drive, Sensor, drive_frame, read_drive, read_sensor, sensor_frame
from swarm.run.runner import Run, execute
from swarm.scenario import spec as scenario

THREE = [  # experiment1 with two followers in a wedge behind the leader
    'robots=[{kind="diff", name="leader", start=[4.0, 6.0, 0.0]}, {kind="diff", count=2}]',
    'formation.shape="wedge"',
]
FOUR = [  # the same with three followers
    'robots=[{kind="diff", name="leader", start=[4.0, 6.0, 0.0]}, {kind="diff", count=3}]',
    'formation.shape="wedge"',
]
# Against the wall clock: one worker runs them in turn (``--dist loadgroup``), while the others
# take the CPU-bound tests; ``-m "not realtime"`` leaves them out.
pytestmark = [pytest.mark.realtime, pytest.mark.xdist_group("realtime")]

STARTUP_S = 30.0  # two cores, four Python processes importing numpy, scipy, pymunk and zenoh at once
SPEED = 2.0  # simulated seconds per wall second (`swarm world --speed`) in the runs below


def command(log_path, args):
    """``python -m swarm.cli.procs ARGS``: the command itself, in a fresh interpreter."""
    log = open(log_path, "w")  # noqa: SIM115 (the child holds it)
    return subprocess.Popen([sys.executable, "-m", "swarm.cli.procs", *args], stdout=log, stderr=log)


class Swarm:
    """A world and one agent per robot, each in its own process, their output in files.

    ``start(log_path, args)`` starts each: :func:`command`, or conftest's ``forked``.
    """

    def __init__(self, tmp_path, scenario, robots, duration, sets=(), speed=SPEED, start=command):
        self._launch = start
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.tmp, self.out, self.duration = tmp_path, tmp_path / "out", duration
        common = [arg for s in sets for arg in ("--set", s)]
        world = ["world", scenario, "--listen", endpoint, "--out", str(self.out), "--duration", str(duration)]
        world += ["--status-every", "0.5"] + (["--speed", str(speed)] if speed is not None else [])
        self.world = self._start("world", [*world, *common])
        self.agents = [
            self._start(f"agent{i}", ["agent", scenario, "--robot", str(i), "--connect", endpoint, *common])
            for i in range(robots)
        ]

    def _start(self, name, args):
        return self._launch(self.tmp / f"{name}.log", args)

    def output(self, name):
        return (self.tmp / f"{name}.log").read_text()

    def world_time(self):
        """The simulated time of the world's latest status line (-1 before the clock starts)."""
        times = re.findall(r"^t=(\d+\.\d+) s", self.output("world"), re.M)
        return float(times[-1]) if times else -1.0

    def wait_for_time(self, t):
        deadline = time.monotonic() + STARTUP_S + t
        while self.world_time() < t:
            assert self.world.poll() is None, self.output("world")
            assert time.monotonic() < deadline, f"the world did not reach t={t} s:\n{self.output('world')}"
            time.sleep(0.02)

    def finish(self):
        """Wait for every process; return the world's metrics."""
        try:
            code = self.world.wait(timeout=STARTUP_S + self.duration)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the world did not end:\n{self.output('world')}")
        assert code == 0, self.output("world")
        for i, agent in enumerate(self.agents):
            agent.wait(timeout=10)  # the end-of-run marker ends them at once
            assert agent.returncode in (0, -9), self.output(f"agent{i}")
        return json.loads((self.out / "metrics.json").read_text())

    def close(self):
        for p in [self.world, *self.agents]:
            if p.poll() is None:
                p.kill()
                p.wait()


@pytest.fixture
def swarms(forked):
    """``swarms(...)``: a :class:`Swarm`, forked unless ``start=`` says otherwise; closed at the end."""
    made = []
    yield lambda *args, **kw: made.append(Swarm(*args, **{"start": forked, **kw})) or made[-1]
    for s in made:
        s.close()


def test_frames_round_trip():
    sensor = Sensor(1.5, (1.0, 2.0, 3.0), (0.4, 0.0, -0.1), (1.5, 0.01, 0.02, 0.03))
    assert read_sensor(sensor_frame(150, sensor)) == sensor
    assert read_sensor(sensor_frame(7, Sensor(0.07, end=True))).end
    drive = Drive(1.5, 0.3, 0.2, leading=True, calibrating=True, term=4)
    assert read_drive(drive_frame(2, 1500, drive)) == drive
    with pytest.raises(ValueError, match="not a drive frame"):
        read_drive(sensor_frame(1, sensor))


@pytest.fixture(scope="module")
def wedge_with_a_killed_agent(tmp_path_factory, forked):
    """experiment1 with three followers in a wedge, closing their loops on range and bearing; the
    last one's agent SIGKILLed at 4 s of 7.

    One run read by the two tests below: what the sensors' readings do, what a dead agent does
    (no log, no plot: the world ends at once, without importing matplotlib).
    """
    sets = [*FOUR, "follower.correction=range_bearing", "output.log=false", "output.plot=false"]
    s = Swarm(tmp_path_factory.mktemp("wedge"), "experiment1", 4, 7, sets, start=forked)
    try:
        s.wait_for_time(4.0)
        s.agents[3].kill()  # SIGKILL: no goodbye, the socket just closes
        yield s, s.finish()
    finally:
        s.close()


def test_range_and_bearing_readings_reach_each_agent_and_move_its_slot(wedge_with_a_killed_agent):
    """With the correction on, the world sends every robot its own sensor's readings in its SENSOR
    frames (10 Hz), and each follower's brain moves its slot by what it sees."""
    sensor = Sensor(1.5, readings=((2, 1.25, -0.5), (0, 3.0, 3.1)))
    assert read_sensor(sensor_frame(150, sensor)).readings == sensor.readings
    s, metrics = wedge_with_a_killed_agent
    assert metrics["status"] == "complete"
    pattern = r"(\d+) range-and-bearing readings \(slot moved ([-+.\d]+), ([-+.\d]+) m\)"
    for robot in (1, 2):
        found = re.search(pattern, s.output(f"agent{robot}"))
        assert found, s.output(f"agent{robot}")
        readings, dx, dy = int(found[1]), float(found[2]), float(found[3])
        assert readings > 90  # three robots in view, 10 Hz, for most of 7 s (measured: 196, 199 of 210)
        assert (dx, dy) != (0.0, 0.0) and np.hypot(dx, dy) < 0.3
    assert metrics["formation"]["robot_1"]["rms_m"] < 0.3


def test_the_follower_follows_a_leader_in_another_process(swarms, tmp_path, forked):
    # The commands themselves, the world and the follower's agent each in a fresh interpreter (the
    # leader's agent is forked, as in the other tests: a third fresh interpreter would start the
    # same command again, some 2 s of CPU), at real time (the default): the agents answer (nearly)
    # every tick even on busy cores, where at --speed 2 they fell to half (measured).
    # The 2 s warm-up, then 4 s on the route.
    def start(log_path, args):
        return (forked if log_path.name == "agent0.log" else command)(log_path, args)

    s = swarms(tmp_path, "experiment1", 2, 6, start=start, speed=None)
    metrics = s.finish()
    assert [a.returncode for a in s.agents] == [0, 0]
    assert metrics["status"] == "complete" and metrics["simulated_s"] == pytest.approx(6.0)
    for robot in ("robot_0", "robot_1"):
        agent = metrics["agents"][robot]
        assert len(agent["seen"]) == 1 and agent["lost"] == [] and agent["present_at_end"]
        assert agent["answers"] > 500  # it answered (nearly) every one of the 600 ticks (measured: 594)
    rt = metrics["realtime"]
    assert rt["speed"] == 1.0 and rt["ticks"] == 600
    assert rt["wall_s"] >= 6.0 - 1e-3  # paced: never faster than real time
    assert 0.0 <= rt["behind_final_s"] < 2.0  # a loose bound: these machines are shared and noisy
    assert metrics["leaders"][0]["robot"] == 0
    lead, follower = (metrics["agents"][r]["distance_m"] for r in ("robot_0", "robot_1"))
    assert lead > 1.1 and follower > 0.8 * lead  # measured: 1.44 m and 1.39 m (0.4 m/s after the warm-up)
    # The same brains as in process, with the same IMU noise (same seed): the same error, give or
    # take what a tick of latency and real time change.
    sc = scenario.load("experiment1", ["output.log=false", "output.plot=false", "comms.transport=local"])
    inproc = execute(Run(sc, tmp_path / "inproc", duration=6), progress=False)
    e2e = inproc["followers"]["robot_1"]["end_to_end"]["rms_m"]
    assert metrics["formation"]["robot_1"]["rms_m"] == pytest.approx(e2e, abs=0.05)
    # Its path moved with the leader's: from the log, the two displacements agree.
    t, poses = read_log(s.out / "run.mcap").poses()
    assert t[-1] == pytest.approx(6.0)
    moved = poses[-1, :, :2] - poses[0, :, :2]
    assert np.hypot(*(moved[1] - moved[0])) < 0.5
    assert (s.out / "trajectory.png").stat().st_size > 0


def test_a_killed_agent_stops_its_robot_and_the_run_goes_on(wedge_with_a_killed_agent):
    s, metrics = wedge_with_a_killed_agent
    assert [a.returncode for a in s.agents] == [0, 0, 0, -9]
    assert metrics["status"] == "complete" and metrics["simulated_s"] == pytest.approx(7.0)
    killed = metrics["agents"]["robot_3"]
    assert len(killed["lost"]) == 1 and 4.0 <= killed["lost"][0]["t"] <= 6.0
    assert not killed["present_at_end"]
    assert killed["distance_since_lost_m"] < 0.15  # it braked to a stop (0.4 m/s at 1.5 m/s²: 5 cm)
    assert killed["lost"][0]["distance_m"] > 0.3  # it had been following
    lead, follower = (metrics["agents"][r]["distance_m"] for r in ("robot_0", "robot_1"))
    assert lead > 1.5 and follower > 0.8 * lead  # the others went on to the end (measured: 1.83 m, 1.83 m)
    assert metrics["agents"]["robot_1"]["lost"] == metrics["agents"]["robot_2"]["lost"] == []
    assert not (s.out / "run.mcap").exists() and not (s.out / "trajectory.png").exists()


def test_killing_the_leaders_agent_elects_a_new_leader_that_leads(swarms, tmp_path):
    s = swarms(tmp_path, "experiment1", 3, 9, [*THREE, "leadership.enabled=true", "output.plot=false"])
    s.wait_for_time(3.0)
    s.agents[0].kill()
    metrics = s.finish()
    lost = metrics["agents"]["robot_0"]["lost"][0]["t"]
    new = [x for x in metrics["leaders"] if x["t"] > lost and x["robot"] is not None]
    assert new, metrics["leaders"]
    assert new[0]["robot"] in (1, 2) and new[0]["term"] > 0 and new[0]["t"] - lost < 3.0
    # The survivors move on: both travel after the handover, the new leader driven by the route.
    t, poses = read_log(s.out / "run.mcap").poses()
    after = t >= new[0]["t"]
    step = np.hypot(*np.diff(poses[after][:, :, :2], axis=0).transpose(2, 0, 1))
    travelled = step.sum(axis=0)
    assert travelled[0] < 0.15  # the old leader stopped where its brain died
    assert travelled[1] > 1.0 and travelled[2] > 1.0  # measured: 2.30 m and 1.82 m (5.8 s after the handover)
    assert re.search(r"leads in term \d+", s.output(f"agent{new[0]['robot']}"))


def test_ctrl_c_ends_the_world_cleanly_and_the_agents_with_it(swarms, tmp_path):
    s = swarms(tmp_path, "experiment1", 2, 60, ["output.plot=false"], speed=None)  # real time, the default
    s.wait_for_time(1.0)
    s.world.send_signal(signal.SIGINT)
    assert s.world.wait(timeout=15) == 130, s.output("world")
    assert [a.wait(timeout=10) for a in s.agents] == [0, 0]  # the end-of-run marker
    metrics = json.loads((s.out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and 1.0 <= metrics["simulated_s"] < 10.0
    assert read_log(s.out / "run.mcap").metrics()["status"] == "interrupted"  # a whole log, footer and all
    assert all("end of run" in s.output(f"agent{i}") for i in range(2))


@pytest.fixture(scope="module")
def relay_across_processes(tmp_path_factory, forked):
    """relay with every robot in its own process: a scheduled rotation and a leader crash.

    One run read by the tests below (a run costs seconds of two busy cores). The first leader
    (elected at about 0.7 s) hands over on the schedule at about 4.7 s, its successor crashes at
    6 s and reboots at 8 s (a new leader took office 0.2-1.1 s after the crash: the handover's
    reason is "crash" only while the old leader is down); the next scheduled handover would come
    after the run's 9 s.
    """
    sets = [
        "leadership.rotate_every=4.0",
        "leadership.crashes=[{t = 6.0, robot = -1, restart = 2.0}]",
        "output.plot=false",
        "output.log=false",
    ]
    s = Swarm(tmp_path_factory.mktemp("relay"), "relay", 5, 9, sets, start=forked)
    try:
        metrics = s.finish()
        events = [json.loads(line) for line in (s.out / "events.jsonl").read_text().splitlines()]
        yield s, metrics, events
    finally:
        s.close()


def test_rotation_and_a_crash_across_five_agent_processes_hand_over_as_in_process(relay_across_processes):
    """Every robot in its own process: the schedule and a crash move the lead, with their reasons in
    the world's events.jsonl, and after each handover the others follow the new leader."""
    s, metrics, events = relay_across_processes
    handovers = [e for e in events if e["kind"] == "handover"]
    reasons = [h["reason"] for h in handovers]
    assert reasons[:2] == ["schedule", "crash"], handovers
    crash = next(e for e in events if e["kind"] == "crash")
    assert crash["was_leader"] and handovers[1]["from"] == crash["robot"]
    assert any(e["kind"] == "restart" and e["robot"] == crash["robot"] for e in events)
    for h in handovers:  # each new leader is followed: the others' agents say so
        followers = [i for i in range(5) if i != h["robot"] and i != crash["robot"]]
        for i in followers:
            assert f"follows robot {h['robot']} in term {h['term']}" in s.output(f"agent{i}"), s.output(
                f"agent{i}"
            )
    report = metrics["leadership"]
    assert [h["reason"] for h in report["handovers"]][:2] == ["schedule", "crash"]
    assert report["formation"]["rms_m"] < 1.0 and metrics["collisions"]["robot"] == 0


def test_the_worlds_summary_has_swarm_runs_headline_keys_where_the_world_can_measure_them(
    relay_across_processes,
):
    """The lead handed over on a schedule and after a crash; the summary agrees with the sections it
    sums up."""
    _, metrics, _ = relay_across_processes
    summary = metrics["summary"]
    assert set(summary) == {
        "formation_rms_m",
        "formation_max_m",
        "robot_collisions",
        "obstacle_collisions",
        "handovers",
        "realtime_behind_max_s",
    }  # no end_to_end_rms_m with leadership, as swarm run (its one-leader summary has it)
    lead = metrics["leadership"]
    assert summary["formation_rms_m"] == lead["formation"]["rms_m"] and 0 < summary["formation_rms_m"] < 1.0
    assert summary["formation_max_m"] == lead["formation"]["max_m"] >= summary["formation_rms_m"]
    assert summary["handovers"] == len(lead["handovers"]) >= 2  # the schedule at 4.7 s, the crash at 6 s
    assert summary["robot_collisions"] == metrics["collisions"]["robot"] >= 0
    assert summary["obstacle_collisions"] == metrics["collisions"]["obstacle"] >= 0
    assert summary["realtime_behind_max_s"] == metrics["realtime"]["behind_max_s"] >= 0


def test_a_world_no_agent_joined_exits_non_zero_on_one_line_with_its_metrics_written(tmp_path, forked):
    out = tmp_path / "w"
    args = [
        "world",
        "experiment1",
        "--listen",
        f"tcp/127.0.0.1:{free_port()}",
        "--duration",
        "1",
        "--speed",
        "4",  # alone, nobody to keep up with
        "--wait",
        "0.5",
    ]
    args += ["--out", str(out), "--set", 'comms.key="k"', "--set", "output.plot=false"]
    world = forked(tmp_path / "stdout", args, errors=tmp_path / "stderr")
    assert world.wait(timeout=STARTUP_S) == 1, (tmp_path / "stderr").read_text()
    errors = (tmp_path / "stderr").read_text().strip().splitlines()
    assert len(errors) == 1 and errors[0].startswith("swarm world: error: no agent connected: waited 0.5 s")
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "complete" and metrics["simulated_s"] == pytest.approx(1.0)
    assert not any(a["seen"] for a in metrics["agents"].values())
    # nobody led: no formation to measure (null), nothing collided, no handover
    assert metrics["summary"] == {
        "end_to_end_rms_m": None,
        "formation_rms_m": None,
        "formation_max_m": None,
        "robot_collisions": 0,
        "obstacle_collisions": 0,
        "handovers": 0,
        "realtime_behind_max_s": metrics["realtime"]["behind_max_s"],
    }


def test_the_worlds_end_to_end_error_is_swarm_runs_in_the_leaders_start_frame(swarms, tmp_path):
    """experiment2's car replays the person's path in the person's start frame (formation.frame =
    "start"): the world measures the car against that slot, as swarm run's summary does."""
    s = swarms(tmp_path, "experiment2", 2, 8, ["output.plot=false", "output.log=false"])
    metrics = s.finish()
    world = metrics["summary"]["end_to_end_rms_m"]
    assert world == pytest.approx(metrics["formation"]["robot_1"]["rms_m"])  # one follower: its own error
    sc = scenario.load("experiment2", ["output.log=false", "output.plot=false", "comms.transport=local"])
    inproc = execute(Run(sc, tmp_path / "inproc", duration=8), progress=False)["summary"]["end_to_end_rms_m"]
    assert world == pytest.approx(inproc, abs=0.05)
