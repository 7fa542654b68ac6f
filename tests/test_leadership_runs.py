"""Rotating leadership in whole runs: the four shipped scenarios, their event logs and transients."""

import json

import pytest

from swarm.run.runner import Run, execute
from swarm.scenario import spec as scenario


def run(name, tmp_path, duration, *overrides):
    # Over the in-process bus, at half the cost: tests/test_transports.py shows that a run over Zenoh
    # is the same run, bit for bit (relay and partition_heal included); the operator's order below
    # still goes over Zenoh.
    local = ["output.log=false", "imu.preset=noiseless", "comms.transport=local"]
    sc = scenario.load(name, [*local, *overrides])
    r = Run(sc, tmp_path / name, duration=duration)
    metrics = execute(r, progress=False)
    events = [json.loads(line) for line in (tmp_path / name / "events.jsonl").read_text().splitlines()]
    return r, metrics, events


NO_PLOT = "output.plot=false"  # for a test that reads only events and metrics (the first one draws)


def leaders_per_term(events):
    seen = {}
    for e in events:
        if e["kind"] == "leader":
            seen.setdefault(e["term"], set()).add(e["robot"])
    return seen


def check_log(events):
    for e in events:
        assert {"t", "kind", "term", "robot"} <= set(e)
    assert all(len(robots) == 1 for robots in leaders_per_term(events).values())  # one leader a term


@pytest.mark.slow
def test_scheduled_rotation_hands_over_every_period_and_recovers(tmp_path):
    # every 8 s instead of the shipped 15 s, so that 19 s hold both handovers and 2.4 s after the
    # second (35 s as shipped); the first election at 0.6 s, so the handovers at 8.6 s and 16.6 s
    _, metrics, events = run("handover_schedule", tmp_path, 19.0, "leadership.rotate_every=8.0")
    check_log(events)
    handovers = [e for e in events if e["kind"] == "handover"]
    assert [h["reason"] for h in handovers] == ["schedule", "schedule"]
    assert handovers[0]["t"] == pytest.approx(8.6, abs=0.2) and handovers[1]["t"] == pytest.approx(
        16.6, abs=0.2
    )
    assert handovers[1]["from"] == handovers[0]["robot"]  # the old leader stays in the swarm
    # Every robot keeps its slot through a handover: with a noiseless IMU it costs the formation
    # almost nothing (it cost metres when the formation was laid out anew around each new leader).
    report = metrics["leadership"]
    assert all(abs(h["transient_m"]) < 0.1 for h in report["handovers"]), report["handovers"]
    assert report["formation"]["rms_m"] < 0.1 and metrics["collisions"]["robot"] == 0
    assert (tmp_path / "handover_schedule" / "trajectory.png").exists()


@pytest.mark.slow
def test_a_scheduled_handover_in_a_bend_goes_to_a_robot_of_the_leaders_rank(tmp_path):
    # Every 10 s (15 s as shipped), the third handover comes at 30.7 s, in a bend, from robot 2
    # (the second rank): round robin gives robot 3, a rank back, whose lead turns the formation's
    # frame by 1.9° (+0.08 m, measured); robot 1 beside it heads as it does (−0.2°, +0.00 m). As
    # shipped the same comes at 45.7 s: 4.6° and +0.22 m against −0.2° and +0.04 m.
    _, metrics, events = run("handover_schedule", tmp_path, 31.5, NO_PLOT, "leadership.rotate_every=10.0")
    handovers = [(e["reason"], e["from"], e["robot"]) for e in events if e["kind"] == "handover"]
    assert handovers == [("schedule", 0, 1), ("schedule", 1, 2), ("schedule", 2, 1)]
    third = metrics["leadership"]["handovers"][2]
    assert abs(third["heading_step_deg"]) < 1.0 and third["transient_m"] < 0.05, third


@pytest.mark.slow
def test_low_battery_hands_over_to_the_fullest(tmp_path):
    # the handover at 16.4 s (robot 0 starts at 45 %, leading drains it below 30 %): 19 s hold it
    r, _, events = run("handover_battery", tmp_path, 19.0, NO_PLOT)
    check_log(events)
    handover = next(e for e in events if e["kind"] == "handover")
    assert handover["reason"] == "battery" and handover["robot"] == 1  # robot 1 starts fullest
    assert r.leadership.battery[0] < 0.3


@pytest.mark.slow
def test_a_crashed_leader_is_replaced_quickly_and_steps_down_on_return(tmp_path):
    # the crash brought forward from 20 s to 10 s and the reboot from 35 s to 16 s (the formation has
    # settled by 10 s), then 3 s (some ten election timeouts) back in the swarm: 19 s instead of 38 s
    crash = "leadership.crashes=[{t = 10.0, robot = -1, restart = 6.0}]"
    r, metrics, events = run("leader_crash", tmp_path, 19.0, NO_PLOT, crash)
    check_log(events)
    crash = next(e for e in events if e["kind"] == "crash")
    after = next(e for e in events if e["kind"] == "leader" and e["t"] > crash["t"])
    assert after["robot"] != crash["robot"]
    assert after["t"] - crash["t"] < 2.0  # liveliness loss, then one election timeout
    assert any(e["kind"] == "restart" and e["robot"] == crash["robot"] for e in events)
    assert not any(
        e["kind"] == "leader" and e["robot"] == crash["robot"] and e["t"] > crash["t"] for e in events
    )
    assert r.agents[crash["robot"]].following == after["robot"]  # back, and following the new leader
    assert metrics["leadership"]["handovers"][0]["reason"] == "crash"


@pytest.mark.slow
def test_a_partitioned_minority_elects_nobody_and_rejoins_after_the_heal(tmp_path):
    # the partition brought forward from 15-30 s to 8-16 s (the minority steps down at 16.01 s),
    # then 4 s healed: 20 s instead of 34 s
    cut = "comms.faults.partitions=[{start = 8.0, end = 16.0, groups = [[0, 1]]}]"
    r, _, events = run("partition_heal", tmp_path, 20.0, NO_PLOT, cut)
    check_log(events)
    minority = {0, 1}
    during = [e for e in events if e["kind"] == "leader" and 8.0 <= e["t"] < 16.0]
    assert during and all(e["robot"] not in minority for e in during)  # the majority (2, 3, 4) elects
    new = during[0]["robot"]
    assert all(r.agents[i].following == new for i in minority)  # healed: the minority follows it
    assert not any(e["kind"] == "term" and e["robot"] in minority and 8.0 <= e["t"] < 16.0 for e in events)


def test_an_operators_order_hands_the_lead_to_the_named_robot(tmp_path):
    _, _, events = run(
        "handover_schedule",
        tmp_path,
        7.5,  # the order at 6 s, the handover by 7 s at the latest (measured: 6.04 s); was 12 s
        "leadership.rotate_every=0",
        "leadership.commands=[{t = 6.0, robot = 3}]",
        "comms.transport=zenoh",
    )
    check_log(events)
    handover = next(e for e in events if e["kind"] == "handover")
    assert (handover["robot"], handover["reason"]) == (3, "command")
    assert 6.0 < handover["t"] < 7.0


@pytest.mark.slow
def test_the_log_follows_every_handover_references_and_symbol_terms(tmp_path):
    """Caught neither before: references froze at the first handover (a former leader got none), and
    ``/symbols`` said term 0 while the wire carried terms 1, 2, 3."""
    from swarm.log.runlog import read_log

    sc = scenario.load(
        "handover_schedule",
        ["imu.preset=noiseless", "comms.transport=local", "output.plot=false", "leadership.rotate_every=4.0"],
    )
    r = Run(sc, tmp_path / "log", duration=16.0)
    execute(r, progress=False)
    events = [json.loads(line) for line in (tmp_path / "log" / "events.jsonl").read_text().splitlines()]
    terms = {e["term"]: (e["t"], e["robot"]) for e in events if e["kind"] == "leader" and e["term"] > 0}
    assert len(terms) == 4  # the first election and three scheduled handovers
    log = read_log(tmp_path / "log" / "run.mcap")
    for t, message in log.messages("/symbols"):
        if t > terms[1][0]:
            serving = max(term for term, (start, _) in terms.items() if start < t)
            assert (message["term"], message["robot"]) in {
                (serving, terms[serving][1]),
                (serving - 1, terms[serving - 1][1] if serving > 1 else None),
            }
    assert {m["term"] for _, m in log.messages("/symbols")} >= set(terms)
    formation = log.messages(
        "/formation"
    )  # what the live view plots: the error around the leader of the moment
    assert len(formation) > 100 and all(len(m["error_m"]) == r.n for _, m in formation)
    last = formation[-1][1]
    assert last["error_m"][terms[4][1]] is None and last["mean_m"] >= 0.0  # the leader has no slot
    first_leader = terms[1][1]
    after = [m for t, m in log.messages(f"/reference/robot_{first_leader}") if t > terms[2][0]]
    assert after and len(after[-1]["poses"]) > 0  # the former leader follows, and its reference is logged
    for follower in r.current_followers():
        last = log.messages(f"/reference/robot_{follower.robot}")[-1][1]
        assert len(last["poses"]) == len(follower.reference) > 0  # the brain of the moment, not a frozen one
