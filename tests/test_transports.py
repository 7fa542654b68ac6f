"""A run over Zenoh (one session per robot, loopback) is exactly the run over the in-process bus."""

import json

import numpy as np
import pytest

from swarm.run.runner import Run, execute
from swarm.scenario import spec as scenario


def outcome(name, transport, tmp_path, duration, *overrides):
    sc = scenario.load(
        name, [f"comms.transport={transport}", "output.log=false", "output.plot=false", *overrides]
    )
    run = Run(sc, tmp_path / transport, duration=duration)
    metrics = execute(run, progress=False)
    events = (tmp_path / transport / "events.jsonl").read_text()
    _, poses, _ = run.trace.arrays()
    return json.dumps(metrics, sort_keys=True), events, poses


# The leadership scenarios' events brought forward, so that a short run holds them all. relay: an
# election, a scheduled handover at 4.1 s, the leader's crash at 6 s (prevotes and votes refused,
# then a new leader) and its reboot at 8 s. partition_heal: the majority elects at 3.65 s, and at
# the heal (6 s) the old leader steps down.
RELAY_SOON = ("leadership.rotate_every=3.5", "leadership.crashes=[{t = 6.0, robot = -1, restart = 2.0}]")
HEAL_SOON = ("comms.faults.partitions=[{start = 3.0, end = 6.0, groups = [[0, 1]]}]",)


@pytest.mark.parametrize(
    ("name", "duration", "overrides"),
    [
        ("experiment1", 8.0, ()),
        ("relay", 9.0, RELAY_SOON),  # elections, a scheduled handover, a crash and a reboot
        ("partition_heal", 7.5, ("comms.faults.loss=0.05", *HEAL_SOON)),  # faults are drawn identically too
        ("experiment1", 8.0, ("comms.zenoh.recovery=64",)),  # through zenoh.ext's advanced pub/sub
    ],
)
@pytest.mark.slow
def test_zenoh_and_local_runs_are_identical(name, duration, overrides, tmp_path):
    zenoh = outcome(name, "zenoh", tmp_path, duration, *overrides)
    local = outcome(name, "local", tmp_path, duration, *overrides)
    assert zenoh[0] == local[0]
    assert zenoh[1] == local[1]
    assert np.array_equal(zenoh[2], local[2])
