"""Nothing from outside crashes, stalls or takes over a swarm: attacks on real runs over Zenoh.

Every attacker here is an outside Zenoh session on loopback (multicast
scouting off, an explicit ``tcp/127.0.0.1`` endpoint: the run's hub), doing
to a running swarm what anyone on its network could: declaring presence
tokens, replaying captured frames, forging or misaddressing frames, sending
junk attachments. Each test asserts that the run survives, keeps its leader
(or elects a new one after a real crash) and that what it dropped is counted
in ``metrics.json`` and in the event log. Nothing sleeps and hopes: the runs
step in lockstep, and the outsider's traffic is polled for with deadlines.
"""

import contextlib
import json
import re
import struct
import time

import pytest
import zenoh

from agents.election import HEARTBEAT, LEADER, election_key
from comms import keys
from comms.wire import Frame, Kind, RunKey, encode
from comms.zenoh_config import free_port, session_config
from swarm.procs.agent import AgentOptions, AgentProcess
from swarm.procs.world import WorldOptions, WorldProcess
from swarm.run.runner import OPEN_WARNING, Run, execute
from swarm.scenario import spec as scenario

THREE = 'robots=[{kind="diff", name="alpha", start=[8.0, 14.0, 0.0]}, {kind="diff", count=2}]'
QUIET = ["output.log=false", "output.plot=false", "imu.preset=noiseless", THREE]
SECRET = "hostile-test-key"


def leader_run(tmp_path, name, *overrides, key=SECRET):
    """A three-robot leader_crash over Zenoh, keyed unless ``key`` is empty, ready to step."""
    sc = scenario.load("leader_crash", [*QUIET, f'comms.key="{key}"', "leadership.crashes=[]", *overrides])
    return Run(sc, tmp_path / name)


@contextlib.contextmanager
def outsider(run):
    """A Zenoh session that is none of the run's: a client of its hub, like anyone on the network."""
    session = zenoh.open(session_config("client", [], list(run.network.endpoints)))
    try:
        yield session
    finally:
        session.close()


def step_until(run, t):
    while run.world.t < t - 1e-9:
        run.step()


def step_for_events(run, t):
    """Step until ``t``; return every event of those steps."""
    events = []
    while run.world.t < t - 1e-9:
        run.step()
        events += run.events
    return events


def electors(run):
    """Every robot's own elector (the robots decide their roles: agents.role)."""
    return [run.agents[i].role.elector for i in range(run.n)]


def leader_of(run):
    """(robot, term) of the one robot whose elector leads, after checking no two do."""
    leading = [(e.term, i) for i, e in enumerate(electors(run)) if e.role == LEADER]
    assert len(leading) == 1, leading
    term, robot = leading[0]
    return robot, term


def wait_for(condition, run=None, timeout=5.0, events=None):
    """Poll ``condition`` (stepping ``run`` if given, so that its buses drain) until it holds.

    The steps' events go to ``events`` if given (a list): a step may report drops.
    """
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "condition not met before the deadline"
        if run is not None:
            run.step()
            if events is not None:
                events += run.events
        else:
            time.sleep(1e-3)


def finish(run):
    """Run to the end with ``execute``; the metrics and the event lines it wrote."""
    metrics = execute(run, progress=False)
    events = [json.loads(line) for line in (run.out / "events.jsonl").read_text().splitlines()]
    assert json.loads((run.out / "metrics.json").read_text())["dropped"] == metrics["dropped"]
    return metrics, events


def drop_events(events, reason):
    return sum(e["reasons"].get(reason, 0) for e in events if e["kind"] == "dropped")


# -- item 2: a fake presence token for a robot that does not exist ----------------------------------


def test_a_token_for_a_robot_that_does_not_exist_is_ignored_and_counted(tmp_path):
    run = leader_run(tmp_path, "token", "duration=3.0")
    with outsider(run) as attacker:
        step_until(run, 1.0)
        lead = leader_of(run)
        tokens = [
            attacker.liveliness().declare_token(keys.presence(run.scenario.swarm, r)) for r in (7, 99999)
        ]
        early: list[dict] = []  # the steps' own drop reports, before execute writes the file
        wait_for(lambda: run.leadership.dropped()["unknown_presence"] == 2, run, events=early)
        metrics, events = finish(run)  # once this crashed: IndexError, index 7 is out of bounds
        events = early + events
        for token in tokens:
            token.undeclare()
    assert metrics["status"] == "complete"
    assert leader_of(run) == lead
    assert metrics["dropped"]["shared"] == {"unknown_presence": 2}  # 99999 is no robot's id at all
    robots = metrics["dropped"]["robots"]  # each robot's own presence watch ignored them too
    assert all(robots[f"robot_{i}"] == {"unknown_presence": 2} for i in range(run.n))
    assert drop_events(events, "unknown_presence") == 2 * (run.n + 1)


# -- item 3: fake tokens must not inflate the roster and block elections -----------------------------


def test_ten_fake_tokens_do_not_stop_the_swarm_electing_after_its_leader_crashes(tmp_path):
    crash = "leadership.crashes=[{t = 2.5, robot = -1}]"
    run = leader_run(tmp_path, "tokens", "duration=5.0", crash)
    swarm = run.scenario.swarm
    with outsider(run) as attacker:
        step_until(run, 1.0)
        old, _ = leader_of(run)
        tokens = [attacker.liveliness().declare_token(keys.presence(swarm, r)) for r in range(3, 13)]
        wait_for(lambda: run.leadership.dropped()["unknown_presence"] == 10, run)
        metrics, events = finish(run)
        for token in tokens:
            token.undeclare()
    crashed = next(e for e in events if e["kind"] == "crash")
    handover = next(e for e in events if e["kind"] == "handover")
    assert crashed["robot"] == old and crashed["t"] == pytest.approx(2.5, abs=0.02)
    assert handover["reason"] == "crash" and handover["robot"] != old
    assert handover["t"] - crashed["t"] < 1.5  # liveliness says it left, then one shortened timeout
    assert all(e.roster == {0, 1, 2} for e in electors(run))  # the tokens joined no roster
    assert metrics["dropped"]["shared"]["unknown_presence"] == 10
    live = [i for i in range(run.n) if i != old]
    assert all(metrics["dropped"]["robots"][f"robot_{i}"]["unknown_presence"] == 10 for i in live)


# -- item 4: frames captured in an earlier run with the same key -------------------------------------


def capture(session, swarm):
    """Record everything published under the swarm's keys: (key, payload) pairs, in arrival order."""
    return session.declare_subscriber(f"swarm/{swarm}/**", zenoh.handlers.RingChannel(1 << 16))


def recorded(subscriber):
    out = []
    while (sample := subscriber.try_recv()) is not None:
        out.append((str(sample.key_expr), sample.payload.to_bytes()))
    return out


def meant_for(key, robot):
    """Whether robot ``robot``'s elector decodes what comes on ``key`` (not its own, not for another)."""
    own = key.split("/")[3] == str(robot)
    return (key.endswith("/election") and not own) or key.endswith(f"/election/{robot}")


def test_frames_replayed_from_yesterdays_run_or_from_earlier_in_this_one_are_dropped(tmp_path):
    # Yesterday: the lead rotates every 2 s, so the terms climb to 3 and more.
    yesterday = leader_run(tmp_path, "yesterday", "duration=7.0", "leadership.rotate_every=2.0")
    with outsider(yesterday) as spy:
        tap = capture(spy, yesterday.scenario.swarm)
        step_until(yesterday, 7.0)
        old = recorded(tap)
        tap.undeclare()
    yesterday.close()
    assert max(frame_term(p) for k, p in old if "/election" in k) >= 3 and len(old) > 100
    # Today, the same key: term 1 holds until the replay; then yesterday's frames of terms 3 and more.
    today = leader_run(tmp_path, "today", "duration=4.0")
    with outsider(today) as attacker:
        tap = capture(attacker, today.scenario.swarm)
        step_until(today, 1.5)
        lead = leader_of(today)
        assert lead[1] == 1
        earlier = recorded(tap)  # today's own frames, to replay too
        replayed = old + earlier
        for key, payload in replayed:
            attacker.put(key, payload)
        expected = {r: sum(meant_for(k, r) for k, _ in replayed) for r in range(3)}
        wait_for(lambda: all(today.dropped()[0][r]["replayed"] >= expected[r] for r in range(3)), today)
        metrics, events = finish(today)
        tap.undeclare()
    assert leader_of(today) == lead  # still term 1, still the same leader: nobody adopted term 3
    assert not [e for e in events if e["kind"] == "term" and e["t"] > 1.5]
    dropped = metrics["dropped"]
    for r in range(3):
        assert dropped["robots"][f"robot_{r}"]["replayed"] >= expected[r] > 50
    assert dropped["shared"]["replayed"] > 0  # yesterday's symbols, refused by the followers' host
    assert drop_events(events, "replayed") == dropped["total"]["replayed"]


def frame_term(payload):
    """The header's term, read as docs/wire.md says (a u32 at byte 16)."""
    return int.from_bytes(payload[16:20], "big")


# -- item 5: a frame on one robot's key claiming to be another -------------------------------------


def test_a_frame_whose_header_names_another_sender_than_its_key_is_dropped(tmp_path):
    order = "leadership.commands=[{t = 2.5, robot = 2}]"  # the operator's orders still go through
    run = leader_run(tmp_path, "sender", "duration=4.0", order)
    swarm = run.scenario.swarm
    with outsider(run) as insider:  # holds the key and knows the run: only the key's robot is its limit
        step_until(run, 1.5)
        key = RunKey.of(SECRET, run.run_id)
        for seq in range(5):  # robot 1 as the leader of term 10**6, on robot 2's key
            frame = Frame(Kind.HEARTBEAT, 10**6, 1, seq + 1, run.world.t, HEARTBEAT.pack(1.0) + b"\x00\x00")
            insider.put(election_key(swarm, 2), encode(frame, key))
        wait_for(lambda: run.dropped()[0][0]["wrong_sender"] >= 5, run)
        metrics, events = finish(run)
    assert all(e.term < 10**6 for e in electors(run))
    handover = next(e for e in events if e["kind"] == "handover")
    assert (handover["robot"], handover["reason"]) == (2, "command")
    robots = metrics["dropped"]["robots"]
    assert robots["robot_0"]["wrong_sender"] == robots["robot_1"]["wrong_sender"] == 5
    assert "wrong_sender" not in robots["robot_2"]  # its own key: it skips its own broadcasts unread


# -- item 6: a keyless swarm says, once, that it is anyone's ----------------------------------------


def test_a_keyless_run_over_zenoh_says_it_is_open_to_anyone_and_a_forger_shows(tmp_path, capsys):
    run = leader_run(tmp_path, "open", "duration=2.5", key="")
    warning = capsys.readouterr().err
    assert warning.count("open to anyone on the network") == 1
    assert OPEN_WARNING.format(who="swarm run") in warning
    with outsider(run) as forger:
        step_until(run, 1.0)
        lead, _ = leader_of(run)
        other = (lead + 1) % 3
        forged = Frame(Kind.HEARTBEAT, 10**6, other, 10**6, 1.0, HEARTBEAT.pack(1.0) + b"\x00\x00")
        forger.put(election_key(run.scenario.swarm, other), encode(forged, RunKey(b"", run.run_id)))
        wait_for(lambda: electors(run)[lead].term == 10**6, run)
        deposed = electors(run)[lead].role != LEADER  # without a key anyone can depose the leader
        finish(run)  # (it may win the next election again: the forger sends no heartbeats in its term)
    assert deposed
    assert capsys.readouterr().err.count("open to anyone") == 0  # said once, at the start
    local = scenario.load("leader_crash", [*QUIET, "comms.transport=local", "duration=0.1"])
    Run(local, tmp_path / "local").close()
    assert "open to anyone" not in capsys.readouterr().err  # nothing on the network: nothing to say


def test_a_keyless_world_and_agent_say_so_once_on_stderr(tmp_path, capsys, monkeypatch):
    sc = scenario.load("experiment1", ["output.log=false", "output.plot=false"])
    options = WorldOptions(listen=f"tcp/127.0.0.1:{free_port()}", wait=0.0, status_every=0.0)
    WorldProcess(sc, tmp_path / "world", options, duration=0.05).execute()
    err = capsys.readouterr().err
    assert err.count("open to anyone") == 1 and OPEN_WARNING.format(who="swarm world") in err
    agent = AgentProcess(sc, 0, AgentOptions(wait=0.0))
    monkeypatch.setattr(agent, "_connect", lambda: (_ for _ in ()).throw(KeyboardInterrupt))
    assert agent.execute() == 130
    err = capsys.readouterr().err
    assert err.count("open to anyone") == 1 and OPEN_WARNING.format(who="swarm agent") in err
    keyed = scenario.load("experiment1", ["output.log=false", "output.plot=false", f'comms.key="{SECRET}"'])
    agent = AgentProcess(keyed, 0, AgentOptions(wait=0.0))
    monkeypatch.setattr(agent, "_connect", lambda: (_ for _ in ()).throw(KeyboardInterrupt))
    assert agent.execute() == 130
    assert "open to anyone" not in capsys.readouterr().err


# -- item 7: junk the transport itself drops, counted per robot --------------------------------------


def test_junk_attachments_and_garbage_frames_are_counted_per_robot(tmp_path):
    run = leader_run(tmp_path, "junk", "duration=2.0")
    swarm = run.scenario.swarm
    with outsider(run) as attacker:
        step_until(run, 1.0)
        lead = leader_of(run)
        for _ in range(3):
            attacker.put(election_key(swarm, 2), b"x", attachment=b"not a stamp")
            attacker.put(election_key(swarm, 2), b"garbage")
        # A stamp of the right size, for a sequence a bus of the run has not reached: it would be held
        # for ever.
        bus = min(run.network.ids)
        attacker.put(election_key(swarm, 2), b"x", attachment=struct.pack("<IQ", bus, 2**62))
        early: list[dict] = []  # a loaded machine may take past a drop report's period to see them
        wait_for(
            lambda: run.dropped()[0][0]["malformed"] >= 3 and run.dropped()[0][0]["bad_attachment"] >= 4,
            run,
            events=early,
        )
        metrics, events = finish(run)
        events = early + events
    assert leader_of(run) == lead
    robots = metrics["dropped"]["robots"]
    assert all(robots[f"robot_{i}"]["bad_attachment"] == 4 for i in range(3))  # every elector's drain
    assert robots["robot_0"]["malformed"] == robots["robot_1"]["malformed"] == 3
    assert metrics["dropped"]["total"] == {"malformed": 6, "bad_attachment": 12}  # robot 2 skips its own key
    assert drop_events(events, "bad_attachment") == 12
    dropped = [e for e in events if e["kind"] == "dropped"]
    assert dropped and all({"t", "kind", "term", "robot", "reasons"} <= set(e) for e in dropped)


# -- items 3 and 4 across processes: a world and three agents, fake tokens, replays, a kill ---------

PROCS = [
    'robots=[{kind="diff", name="leader", start=[4.0, 6.0, 0.0]}, {kind="diff", count=2}]',
    'formation.shape="wedge"',
    "leadership.enabled=true",
    f'comms.key="{SECRET}"',
    "output.log=false",
    "output.plot=false",
]
STARTUP_S = 30.0  # two cores, four Python processes importing numpy, scipy, pymunk and zenoh at once


def start(forked, tmp_path, name, *args):
    """``swarm ARGS`` with PROCS' overrides in a process of its own (forked: tests/conftest.py)."""
    sets = [arg for s in PROCS for arg in ("--set", s)]
    return forked(tmp_path / f"{name}.log", [*args, *sets])


def output(tmp_path, name):
    return (tmp_path / f"{name}.log").read_text()


def world_time(tmp_path):
    times = re.findall(r"^t=(\d+\.\d+) s", output(tmp_path, "world"), re.M)
    return float(times[-1]) if times else -1.0


@pytest.mark.realtime
@pytest.mark.xdist_group("realtime")
def test_across_processes_fake_tokens_and_replays_neither_stall_nor_fool_the_swarm(tmp_path, forked):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "out"
    # At twice real time (the agents keep up, measured): the brains run on the frames' simulated time.
    world = start(forked, tmp_path, "world", "world", "experiment1", "--listen", endpoint, "--out", str(out),
                  "--duration", "6", "--speed", "2", "--status-every", "0.25")  # fmt: skip
    agents = []
    tokens, session = [], None
    try:
        deadline = time.monotonic() + STARTUP_S
        while "listening on" not in output(tmp_path, "world"):
            assert world.poll() is None and time.monotonic() < deadline, output(tmp_path, "world")
            time.sleep(0.02)
        session = zenoh.open(session_config("client", [], [endpoint]))
        # Ten robots that do not exist, announced before any agent: once they made a majority impossible.
        swarm = scenario.load("experiment1", PROCS).swarm
        tokens = [session.liveliness().declare_token(keys.presence(swarm, r)) for r in range(3, 13)]
        tap = capture(session, swarm)
        agent = ["agent", "experiment1", "--connect", endpoint]
        agents = [start(forked, tmp_path, f"agent{i}", *agent, "--robot", str(i)) for i in range(3)]
        while world_time(tmp_path) < 3.0:
            assert world.poll() is None and time.monotonic() < deadline + 3.0, output(tmp_path, "world")
            time.sleep(0.02)
        # Replay what robot 1 and the world said to each other so far, and every election frame.
        heard = [(k, p) for k, p in recorded(tap) if "/robot/1/" in k or "/election" in k]
        drives = sum(k.endswith("/robot/1/drive") for k, _ in heard)
        for key, payload in heard:
            session.put(key, payload)
        agents[0].kill()  # the leader's brain dies: the other two must elect despite the tokens
        code = world.wait(timeout=STARTUP_S)
        assert code == 0, output(tmp_path, "world")
        for agent in agents[1:]:
            assert agent.wait(timeout=10) == 0
    finally:
        for token in tokens:
            token.undeclare()
        if session is not None:
            session.close()
        for p in [world, *agents]:
            if p.poll() is None:
                p.kill()
                p.wait()
    metrics = json.loads((out / "metrics.json").read_text())
    lost = metrics["agents"]["robot_0"]["lost"][0]["t"]
    leaders = [x for x in metrics["leaders"] if x["robot"] is not None]
    assert leaders[0]["robot"] == 0
    new = [x for x in leaders if x["t"] > lost]
    assert new and new[0]["robot"] in (1, 2) and new[0]["t"] - lost < 3.0, metrics["leaders"]
    dropped = metrics["dropped"]
    assert dropped["shared"]["unknown_presence"] == 10
    assert drives > 50 and dropped["robots"]["robot_1"]["replayed"] >= drives
    assert re.search(r"dropped: .*replayed \d+", output(tmp_path, "agent1"))  # its sensors and elections
    assert re.search(r"leads in term \d+", output(tmp_path, f"agent{new[0]['robot']}"))
