"""``comms.faults`` across processes: each agent's brain receives through the scenario's faults, as
in ``swarm run`` (tests/test_faults.py has the fault model itself)."""

import re

import pytest

pytestmark = [pytest.mark.realtime, pytest.mark.xdist_group("realtime")]


def test_a_partition_and_loss_between_agent_processes_cut_off_and_thin_what_each_brain_hears(
    tmp_path, forked
):
    """experiment1 with two followers, robot 2 cut off from the leader for the whole run and a fifth
    of every message lost: robot 1 follows through its losses (keyframes), robot 2 never hears a
    symbol and stands; each agent says what the faults did (measured: robot 1 lost 26 of its
    messages in 8 s, robot 2 had 87 cut off; in 6 s here)."""
    from test_processes import THREE, Swarm

    sets = [
        *THREE,
        "comms.faults.partitions=[{start = 0.0, end = inf, groups = [[0, 1], [2]]}]",
        "comms.faults.loss=0.2",
        "output.log=false",
        "output.plot=false",
    ]
    s = Swarm(tmp_path, "experiment1", 3, 6, sets, start=forked)
    try:
        metrics = s.finish()
    finally:
        s.close()
    travelled = {i: metrics["agents"][f"robot_{i}"]["distance_m"] for i in range(3)}
    assert travelled[1] > 1.0 and travelled[2] < 0.05, travelled  # measured: 2.2 m and 0.0 m

    def faults(i):
        found = re.search(r"faults: (\d+) lost, (\d+) cut off by a partition", s.output(f"agent{i}"))
        assert found, s.output(f"agent{i}")
        return int(found[1]), int(found[2])

    assert faults(1)[0] > 0 and faults(1)[1] == 0
    assert faults(2)[1] > 0
