"""The front handover: the re-forming plan, its wire format, and a run with it."""

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.formation import formation_offsets
from agents.reassign import (
    CLEARANCE,
    SlotPlan,
    closest_approach,
    decode_plan,
    encode_plan,
    front_plan,
    passes_near,
)
from comms import keys
from comms.wire import Frame, Kind, decode, encode
from swarm.run.runner import Run
from swarm.scenario import spec as scenario


def mission(shape: str, followers: int, spacing: float) -> np.ndarray:
    """Every robot's slot, the first leader's (robot 0) at the origin."""
    return np.vstack([[0.0, 0.0], formation_offsets(shape, followers, spacing)])


@settings(max_examples=60, deadline=None)
@given(
    shape=st.sampled_from(["wedge", "line", "column", "circle"]),
    followers=st.integers(1, 7),
    spacing=st.floats(0.8, 3.0),
    leader=st.integers(0, 7),
)
def test_a_plan_puts_the_leader_where_it_is_and_keeps_every_path_clear(shape, followers, spacing, leader):
    slots = mission(shape, followers, spacing)
    leader %= len(slots)
    plan = front_plan(SlotPlan.fixed(slots), slots, 0, leader, 3.0)
    if plan is None:
        return
    frm, to = plan.frm, plan.to
    assert np.array_equal(to[leader], frm[leader])  # the leader does not move in the formation's frame
    # The places are the shape moved, each taken once.
    moved = to - to.mean(axis=0) + slots.mean(axis=0)
    match = np.hypot(*(moved[:, None, :] - slots[None, :, :]).T) < 1e-9
    assert match.any(axis=0).all() and match.any(axis=1).all()
    spacing_min = (
        min(np.hypot(*(a - b)) for a, b in itertools.combinations(slots, 2)) if len(slots) > 1 else 1
    )
    assert closest_approach(frm, to) >= CLEARANCE * spacing_min - 1e-9
    # Checked independently: sampled along the common schedule, every pair keeps the clearance.
    for s in np.linspace(0.0, 1.0, 201):
        where = frm + s * (to - frm)
        gaps = [np.hypot(*(where[i] - where[j])) for i, j in itertools.combinations(range(len(slots)), 2)]
        assert min(gaps, default=math.inf) >= CLEARANCE * spacing_min - 1e-9
    assert plan.duration >= 2.0 and plan.start == 3.0


def test_in_a_wedge_a_first_rank_leader_takes_the_front_and_the_least_motion_is_taken():
    """The first rank's left robot leads: the old leader drops back to the right, and no other
    assignment with clear paths moves the robots less in total (checked against every one)."""
    slots = mission("wedge", 4, 1.5)
    plan = front_plan(SlotPlan.fixed(slots), slots, 0, 1, 0.0)
    shape = slots + (slots[1] - slots[0])  # the front where robot 1 is
    np.testing.assert_allclose(plan.to[1], shape[0])
    total = np.hypot(*(plan.to - slots).T).sum()
    clearance = CLEARANCE * 1.5
    for order in itertools.permutations(range(5)):
        if order[1] != 0:
            continue
        to = shape[list(order)]
        blocked = passes_near(slots, to, slots[1], clearance).any() or closest_approach(slots, to) < clearance
        if not blocked:
            assert np.hypot(*(to - slots).T).sum() >= total - 1e-9


def test_a_robot_right_ahead_is_never_sent_through_the_leader():
    """In a column nobody can pass: the new leader takes the place nearest the front it can (its own)."""
    slots = mission("column", 3, 1.0)
    plan = front_plan(SlotPlan.fixed(slots), slots, 0, 2, 0.0)
    assert plan is not None and np.allclose(plan.to, slots)


def test_the_slots_move_on_one_schedule_from_rest_to_rest():
    plan = SlotPlan(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([[2.0, 0.0], [1.0, 3.0]]), 10.0, 4.0)
    assert plan.offsets(9.0).tolist() == [[0.0, 0.0], [1.0, 0.0]]
    assert plan.offsets(14.0).tolist() == [[2.0, 0.0], [1.0, 3.0]]
    early, late = plan.offsets(10.4), plan.offsets(12.0)
    assert early[0, 0] == pytest.approx(2.0 * (3 * 0.01 - 2 * 0.001))  # smoothstep: slow off the mark
    assert late.tolist() == [[1.0, 0.0], [1.0, 1.5]]  # half-way in time, half-way for both
    assert plan.offsets(12.0)[1].tolist() == [1.0, 1.5]


def test_a_plan_crosses_the_wire_and_a_bad_one_is_refused():
    slots = mission("wedge", 4, 1.5)
    plan = front_plan(SlotPlan.fixed(slots), slots, 0, 1, 20.0)
    frame = decode(encode_plan(plan, 1, 3, 7, 20.0, b"k"), b"k")
    assert frame.kind == Kind.FORMATION and frame.sender == 1 and frame.term == 3
    assert decode_plan(frame, slots).same(plan)
    stop = SlotPlan(plan.offsets(22.0), plan.offsets(22.0), 22.0, 0.0)  # a plan that stops the slots
    assert decode_plan(decode(encode_plan(stop, 1, 3, 8, 22.0)), slots).same(stop)

    def forged(payload: bytes, sender: int = 1) -> Frame:
        return decode(encode(Frame(Kind.FORMATION, 3, sender, 9, 20.0, payload)))

    good = decode(encode_plan(plan, 1, 3, 9, 20.0)).payload
    with pytest.raises(ValueError, match="for 5 robots"):
        decode_plan(forged(good[:-8]), slots)
    with pytest.raises(ValueError, match="the mission has 4"):
        decode_plan(forged(good), slots[:4])
    nan = bytearray(good)
    nan[-8:] = np.array([math.nan], dtype=">f8").tobytes()
    with pytest.raises(ValueError, match="not finite"):
        decode_plan(forged(bytes(nan)), slots)
    skewed = SlotPlan(plan.frm, plan.to * 1.5, plan.start, plan.duration)  # not the formation's shape
    with pytest.raises(ValueError, match="not the formation's"):
        decode_plan(forged(decode(encode_plan(skewed, 1, 3, 9, 20.0)).payload), slots)
    with pytest.raises(ValueError, match="no robot of the mission"):
        decode_plan(forged(good, sender=9), slots)


@pytest.mark.slow
def test_front_handovers_put_each_new_leader_in_front_without_contact():
    """handover_schedule with front handovers: after each re-forming the leader of the moment is,
    in truth, ahead of every robot of the formation; nobody touches; the log has every plan."""
    sc = scenario.load(
        "handover_schedule", ["comms.transport=local", "output.log=false", "formation.handover=front"]
    )
    run = Run(sc, Path("unused"), duration=50.0)
    plans, ahead = [], []
    try:
        for _ in range(5000):
            run.step()
            plans += [e for e in run.events if e["kind"] == "formation"]
            for plan in plans:
                if abs(run.world.t - (plan["start"] + plan["duration"] + 1.0)) < 5e-3:  # settled
                    lead = run.current_leader
                    x, y, th = run.world.pose[lead]
                    rel = run.world.pose[:, :2] - (x, y)
                    along = rel @ np.array([math.cos(th), math.sin(th)])
                    ahead.append((lead, plan["robot"], float(np.delete(along, lead).max())))
        report = run.metrics("complete")
    finally:
        run.close()
    handovers = report["leadership"]["handovers"]
    assert len(plans) >= 2 and [p["robot"] for p in plans] == [h["robot"] for h in handovers][: len(plans)]
    assert ahead and all(lead == robot and most < -0.5 for lead, robot, most in ahead)
    assert report["collisions"]["robot"] == 0
    assert report["leadership"]["formation"]["rms_m"] < 0.15


def test_a_forged_malformed_or_foreign_plan_moves_no_slot_and_is_counted():
    """Plans on the formation keys that no leader made: junk, one without the run's key, a sound
    plan from a robot that does not lead, and a skewed one in the leader's name with the key
    (a robot of the swarm gone wrong). None moves a slot or the lead; each is counted."""
    sc = scenario.load("relay", ["comms.transport=local", "output.log=false", "formation.handover=front"])
    run = Run(sc, Path("unused"), duration=8.0)
    try:
        while run.world.t < 3.0:
            run.step()
        lead = run.current_leader
        term = run.agents[lead].term
        slots = np.array(run.configs[0].slots)
        swarm, rogue = sc.swarm, run.network.connect()
        other = next(i for i in range(run.n) if i != lead)
        sound = front_plan(SlotPlan.fixed(slots), slots, 0, other, 3.0)
        skewed = SlotPlan(slots, slots * 1.5, 3.0, 4.0)
        rogue.publish(keys.formation(swarm, lead), b"\x00junk")
        rogue.publish(keys.formation(swarm, lead), encode_plan(sound, lead, term, 10**6, 3.0))  # no key
        rogue.publish(keys.formation(swarm, other), encode_plan(sound, other, term, 10**6, 3.0, run.key))
        rogue.publish(keys.formation(swarm, lead), encode_plan(skewed, lead, term, 10**6, 3.0, run.key))
        while run.world.t < 6.0:
            run.step()
        robots, _ = run.dropped()
        followers = [i for i in range(run.n) if i not in (lead, other)]
        for i in followers:
            assert run.agents[i].front.plan.same(SlotPlan.fixed(slots))
            assert robots[i]["malformed"] >= 1 and robots[i]["unauthenticated"] >= 1
            assert robots[i]["stale_plan"] >= 1 and robots[i]["bad_payload"] >= 1
        assert run.current_leader == lead and not [e for e in run.events if e["kind"] == "handover"]
    finally:
        run.close()


def test_the_world_process_drives_by_the_leaders_plan_and_drops_any_other(tmp_path):
    """``swarm world`` takes the slots from the leader's FORMATION frames, as its robots do: junk,
    a frame without the run's key, a plan no leader could make, and an older term's are dropped
    and counted; a sound plan from a robot that does not lead moves nothing; the leader's does,
    with a ``formation`` event."""
    import io

    from swarm.procs.world import WorldProcess

    world = WorldProcess(scenario.load("relay", ["formation.handover=front"]), tmp_path)
    world._events, world.log = io.StringIO(), None
    slots = world.plant.offsets
    world.leader, world.leader_term = 1, 3
    sound = front_plan(SlotPlan.fixed(slots), slots, 0, 1, 2.0)
    world._plan(keys.formation("relay", 1), b"\x00junk")
    world._plan(keys.formation("relay", 1), encode_plan(sound, 1, 3, 1, 2.0))  # no key
    world._plan(
        keys.formation("relay", 1),
        encode_plan(SlotPlan(slots, slots * 1.5, 2.0, 4.0), 1, 3, 2, 2.0, world.key),
    )
    world._plan(keys.formation("relay", 2), encode_plan(sound, 2, 3, 1, 2.0, world.key))  # not the leader
    world._follow_plan(2.0)
    assert world.plan.same(SlotPlan.fixed(slots)) and not world.records
    dropped = world.plan_inboxes[1].dropped
    assert dropped["malformed"] == dropped["unauthenticated"] == dropped["bad_payload"] == 1
    world._plan(keys.formation("relay", 1), encode_plan(sound, 1, 3, 3, 2.1, world.key))
    world._plan(keys.formation("relay", 1), encode_plan(SlotPlan.fixed(slots), 1, 2, 4, 2.2, world.key))
    assert world.plan_inboxes[1].dropped["stale_term"] == 1  # term 2 after term 3
    world._follow_plan(2.2)
    assert world.plan.same(sound)
    assert [(e["kind"], e["robot"], e["term"]) for e in world.records] == [("formation", 1, 3)]


@pytest.mark.realtime
@pytest.mark.xdist_group("realtime")
def test_front_handovers_across_processes_re_form_around_the_new_leader(tmp_path, forked):
    """relay with every robot in its own process and front handovers: the first scheduled handover
    (about 4.7 s) re-forms the wedge around its new leader, on the plan it broadcast, which the
    world drives and measures by (the others move metres in the formation's frame; measured
    against the mission's slots they would be that far off)."""
    from test_processes import Swarm

    sets = [
        "formation.handover=front",
        "leadership.rotate_every=4.0",
        "output.log=false",
        "output.plot=false",
    ]
    s = Swarm(tmp_path, "relay", 5, 10, sets, start=forked)
    try:
        metrics = s.finish()
        events = [json.loads(line) for line in (s.out / "events.jsonl").read_text().splitlines()]
    finally:
        s.close()
    handover = next(e for e in events if e["kind"] == "handover")
    plans = [e for e in events if e["kind"] == "formation"]
    assert handover["reason"] == "schedule" and plans and plans[0]["robot"] == handover["robot"]
    plan = SlotPlan(
        np.array(plans[0]["from"]), np.array(plans[0]["to"]), plans[0]["start"], plans[0]["duration"]
    )
    moved = np.hypot(*(plan.offsets(10.0) - plan.frm).T)
    assert moved.max() > 1.0  # measured: 1.7 m by the end
    assert metrics["leadership"]["formation"]["rms_m"] < 0.15  # measured: 0.04 m
    assert metrics["collisions"]["robot"] == 0
