"""The live view: a Foxglove WebSocket client connects, subscribes and receives what the run logs."""

import asyncio
import json
import struct

import pytest

pytest.importorskip("foxglove")
websockets = pytest.importorskip("websockets")

from swarm.log.live import LiveView  # noqa: E402

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]  # the SDK's, then the protocol's older name


async def _receive(url: str, topic: str, live: LiveView, send: bytes) -> tuple[dict, bytes]:
    """Connect as Foxglove does, subscribe to ``topic``, have ``live`` send ``send``; what arrived."""
    async with websockets.connect(url, subprotocols=SUBPROTOCOLS) as ws:
        channels: dict[str, dict] = {}
        while topic not in channels:
            message = json.loads(await asyncio.wait_for(ws.recv(), 5))
            if message["op"] == "advertise":
                channels.update({c["topic"]: c for c in message["channels"]})
        channel = channels[topic]
        subscribe = {"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channel["id"]}]}
        await ws.send(json.dumps(subscribe))
        for _ in range(100):  # the subscription reaches the server's thread
            if live.watched:
                break
            await asyncio.sleep(0.01)
        live.log(topic, channel["schemaName"], 2_000_000_000, send)
        frame = await asyncio.wait_for(ws.recv(), 5)
        return channel, frame


def test_a_client_subscribes_to_tf_and_receives_the_transforms_as_logged():
    live = LiveView(port=0)
    try:
        assert not live.watched  # /tf is advertised from the start, nobody subscribed yet
        sent = b'{"transforms":[{"parent_frame_id":"world","child_frame_id":"robot_0"}]}'
        channel, frame = asyncio.run(_receive(live.url, "/tf", live, sent))
        assert channel["encoding"] == "json" and channel["schemaEncoding"] == "jsonschema"
        assert json.loads(channel["schema"])["title"] == "foxglove.FrameTransforms"
        opcode, subscription, log_time = frame[0], *struct.unpack_from("<IQ", frame, 1)
        assert (opcode, subscription, log_time) == (1, 7, 2_000_000_000)  # MESSAGE_DATA, ours, its time
        assert frame[13:] == sent
    finally:
        live.close()


def test_pacing_holds_a_watched_run_to_the_wall_clock_and_leaves_an_unwatched_one_alone():
    import time

    live = LiveView(port=0, speed=2.0)
    try:
        began = time.monotonic()
        for k in range(50):
            live.pace(k * 0.1)  # nobody watching: no waiting
        assert time.monotonic() - began < 0.2
        live._subscribers.on_subscribe(None, None)  # as the SDK reports a viewer's subscription
        began = time.monotonic()
        for k in range(6):
            live.pace(k * 0.1)  # 0.5 s simulated at 2× real time: 0.25 s of wall time
        assert 0.2 <= time.monotonic() - began < 0.6
    finally:
        live.close()


def test_a_port_in_use_is_one_clear_error():
    first = LiveView(port=0)
    try:
        with pytest.raises(OSError, match=f"cannot serve the live view on 127.0.0.1:{first.port}"):
            LiveView(port=first.port)
    finally:
        first.close()


def test_a_run_streams_its_tf_live_while_it_writes_its_log(tmp_path):
    import threading

    from swarm.run.runner import Run, execute
    from swarm.scenario import load

    sc = load("experiment1", ["comms.transport=local", "output.plot=false"])
    live = LiveView(port=0, speed=8.0)
    run = Run(sc, tmp_path / "live", duration=4.0)
    worker = threading.Thread(target=execute, args=(run,), kwargs={"progress": False, "live": live})
    worker.start()
    try:

        async def watch() -> dict:
            async with websockets.connect(live.url, subprotocols=SUBPROTOCOLS) as ws:
                channels: dict[str, dict] = {}
                while "/tf" not in channels:
                    message = json.loads(await asyncio.wait_for(ws.recv(), 10))
                    if message["op"] == "advertise":
                        channels.update({c["topic"]: c for c in message["channels"]})
                sub = {"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channels["/tf"]["id"]}]}
                await ws.send(json.dumps(sub))
                while True:
                    frame = await asyncio.wait_for(ws.recv(), 10)
                    if isinstance(frame, bytes):
                        return json.loads(frame[13:])

        transforms = asyncio.run(watch())["transforms"]
    finally:
        worker.join(30)
        live.close()
    assert [tf["child_frame_id"] for tf in transforms] == ["robot_0", "robot_1"]
    assert (tmp_path / "live" / "run.mcap").stat().st_size > 0  # the file is written as well


def test_swarm_run_live_says_where_to_connect(tmp_path, capsys):
    from swarm.cli.main import main

    args = [
        "run",
        "experiment1",
        "--duration",
        "3",
        "--transport",
        "local",
        "--quiet",
        "--out",
        str(tmp_path),
    ]
    assert main([*args, "--live", "0", "--set", "output.plot=false"]) == 0
    assert "live view: open ws://127.0.0.1:" in capsys.readouterr().err


@pytest.mark.realtime
@pytest.mark.xdist_group("realtime")
def test_swarm_world_streams_its_tf_live_at_its_own_speed(tmp_path, forked):
    """A viewer connects to a `swarm world --live` process while it waits for its agents: once two
    agent processes join it gets the scene and the robots' transforms (no file asked for), and the
    world keeps to --speed: 6 simulated seconds at 2x in about 3 wall seconds."""
    import re
    import time

    from comms.zenoh_config import free_port

    endpoint, port, out = f"tcp/127.0.0.1:{free_port()}", free_port(), tmp_path / "out"
    common = ["--set", "output.plot=false", "--set", "output.log=false"]
    world = ["world", "experiment1", "--listen", endpoint, "--out", str(out), "--duration", "6"]
    # Each command in a process of its own, forked from a warm interpreter (tests/conftest.py).
    procs = [forked(tmp_path / "world.log", [*world, "--live", str(port), "--speed", "2", *common])]

    def world_log() -> str:
        return (tmp_path / "world.log").read_text()

    async def watch() -> tuple[dict, dict[str, list[tuple[int, dict]]]]:
        async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS) as ws:
            channels: dict[str, dict] = {}
            while not {"/tf", "/scene"} <= set(channels):
                message = json.loads(await asyncio.wait_for(ws.recv(), 10))
                if message["op"] == "advertise":
                    channels.update({c["topic"]: c for c in message["channels"]})
            topics = {1: "/tf", 2: "/scene"}
            subs = [{"id": k, "channelId": channels[topic]["id"]} for k, topic in topics.items()]
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            # Only now the agents: the world waits for them, watched (an agent takes a moment to
            # start, the subscription milliseconds to reach the world's server).
            agent = ["agent", "experiment1", "--connect", endpoint]
            procs.extend(forked(tmp_path / f"agent{i}.log", [*agent, "--robot", str(i)]) for i in range(2))
            got: dict[str, list[tuple[int, dict]]] = {"/tf": [], "/scene": []}
            while not got["/tf"] or got["/tf"][-1][0] < 5_000_000_000:  # until 5 s of the world's time
                frame = await asyncio.wait_for(ws.recv(), 40)  # the clock starts once both agents are in
                if isinstance(frame, bytes):
                    opcode, subscription, log_time = frame[0], *struct.unpack_from("<IQ", frame, 1)
                    assert opcode == 1  # MESSAGE_DATA
                    got[topics[subscription]].append((log_time, json.loads(frame[13:])))
            return channels, got

    try:
        deadline = time.monotonic() + 30
        while f"live view: open ws://127.0.0.1:{port}" not in world_log():
            assert procs[0].poll() is None and time.monotonic() < deadline, world_log()
            time.sleep(0.02)
        channels, got = asyncio.run(watch())
        assert procs[0].wait(timeout=30) == 0, world_log()
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait()
    assert {"/tf", "/poses", "/scene", "/events", "/metrics"} <= set(channels)  # the log's own topics
    assert json.loads(channels["/tf"]["schema"])["title"] == "foxglove.FrameTransforms"
    assert re.search(r"clock started after", world_log())
    scene = got["/scene"][0][1]  # sent when the clock started: this viewer was already there
    assert {"robot_0", "robot_1"} <= {e["id"] for e in scene["entities"]}, scene
    frames = got["/tf"]
    times = [t for t, _ in frames]
    assert times == sorted(times) and len(frames) > 20  # 20 Hz of the world's time
    first, last = (
        {tf["child_frame_id"]: tf["translation"] for tf in f["transforms"]}
        for _, f in (frames[0], frames[-1])
    )
    assert sorted(first) == ["robot_0", "robot_1"]
    assert last["robot_0"]["x"] - first["robot_0"]["x"] > 0.3  # the leader drove after the 2 s warm-up
    metrics = json.loads((out / "metrics.json").read_text())
    rt = metrics["realtime"]
    assert rt["speed"] == 2.0 and 3.0 - 1e-3 <= rt["wall_s"] < 5.5  # real time would take 6 s
    assert not (out / "run.mcap").exists()  # output.log off: the viewers got the messages all the same


@pytest.mark.xdist_group("realtime")  # forked from the fork server that worker keeps (tests/conftest.py)
def test_swarm_world_live_without_the_sdk_says_which_extra_on_one_line(tmp_path, forked):
    from comms.zenoh_config import free_port

    # the fork server never imports the SDK (swarm.log.live imports it when a view starts)
    args = ["world", "experiment1", "--listen", f"tcp/127.0.0.1:{free_port()}", "--live", "0", "--wait", "0"]
    args += ["--duration", "3", "--out", str(tmp_path / "w")]
    errors = tmp_path / "stderr"
    world = forked(tmp_path / "stdout", args, errors=errors, hide=("foxglove",))
    try:
        assert world.wait(timeout=60) != 0
    finally:
        world.kill()
    stderr = errors.read_text()
    assert stderr.strip().splitlines() == ["--live needs the Foxglove SDK: pip install '.[live]'"], stderr
    assert not (tmp_path / "w").exists()  # refused before the world opened anything
