"""What a run records tick by tick: the trace in preallocated arrays, and the one tick path
(``Recorder``) that ``swarm run`` and ``swarm bench sim`` share."""

from pathlib import Path

import numpy as np

from swarm.run.runner import Recorder, Run, Trace, execute
from swarm.scenario import spec as scenario


def test_a_trace_grows_past_its_capacity_and_keeps_every_row() -> None:
    rng = np.random.default_rng(0)
    rows = [
        (float(k), rng.random((3, 3)), rng.random(2), k % 3, rng.random((3, 2)), rng.random(3) > 0.5)
        for k in range(5)
    ]
    trace = Trace(3, capacity=2)
    for row in rows:
        trace.record(*row)
    assert trace.size == 5 and trace.odometry is None
    columns = (trace.t, trace.poses, trace.estimate, trace.leaders, trace.offsets, trace.alive)
    for k, column in enumerate(columns):
        np.testing.assert_array_equal(column, np.array([row[k] for row in rows]))


def test_the_trace_holds_what_the_world_and_the_leader_were_at_each_leader_sample() -> None:
    """The arrays equal a plain list of copies taken beside the run (as the trace was before)."""
    sc = scenario.load("relay", ["comms.transport=local", "odometry.preset=typical"])
    run = Run(sc, Path("unused"), duration=3.0)
    expected = []
    for _ in range(300):
        run.step()
        s, lead = run.samples, run.current_leader
        if s is not None and lead in s.robot.tolist():
            k = s.robot.tolist().index(lead)
            estimate = run.agents[lead].estimator.position
            alive = run.leadership.alive
            expected.append(
                (
                    float(s.t[k]),
                    run.world.pose.copy(),
                    estimate.copy(),
                    lead,
                    run.offsets.copy(),
                    alive.copy(),
                )
            )
    run.close()
    trace = run.trace
    assert trace.size == len(expected) > 20 and trace.odometry.shape == trace.poses.shape
    columns = (trace.t, trace.poses, trace.estimate, trace.leaders, trace.offsets, trace.alive)
    for k, column in enumerate(columns):
        np.testing.assert_array_equal(column, np.array([row[k] for row in expected]))


def test_a_recorder_ticks_the_run_as_execute_does(tmp_path: Path) -> None:
    """Ticked by hand (as ``swarm bench sim`` does), a run ends where ``execute`` takes it, events too."""
    sc = scenario.load("relay", ["comms.transport=local", "output.log=false", "output.plot=false"])
    ran = Run(sc, tmp_path / "run", duration=4.0)
    execute(ran, progress=False)
    ticked = Run(sc, tmp_path / "ticked", duration=4.0)
    with open(tmp_path / "events.jsonl", "w") as events:
        recorder = Recorder(ticked, events)
        recorder.record({"t": 0.0, "kind": "leader", "term": 0, "robot": ticked.lead, "reason": "scenario"})
        for i in range(400):
            recorder.tick(i)
    ticked.close()
    np.testing.assert_array_equal(ticked.world.pose, ran.world.pose)
    np.testing.assert_array_equal(ticked.trace.poses, ran.trace.poses)
    ticked_events = (tmp_path / "events.jsonl").read_text().splitlines()
    run_events = (tmp_path / "run" / "events.jsonl").read_text().splitlines()
    assert run_events[: len(ticked_events)] == ticked_events  # execute adds the last drop events
    assert any('"kind": "vote"' in line for line in ticked_events)
