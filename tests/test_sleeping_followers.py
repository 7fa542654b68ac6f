"""A run's hosted followers leave their electors alone while their leader's heartbeats come.

In process the run hosts every robot's elector on one host (:class:`agents.election.ElectionHost`),
which takes a heartbeat that only renews a follower's lease for it: a follower's brain then has
nothing to decide at it, and its elector is not ticked. This checks it in a whole run, through a
scheduled handover (``relay`` hands the lead on at 20 s): every tick of a follower's elector had a
frame in its mail, a deadline passed, or news of presence, and between elections there are none.
"""

from agents.election import LEADER
from swarm.run.runner import Run
from swarm.scenario import spec as scenario


def test_a_hosted_followers_elector_is_ticked_only_with_a_frame_or_a_deadline(tmp_path):
    sc = scenario.load("relay", ["comms.transport=local", "follower.correction=none"])
    run = Run(sc, tmp_path / "relay", duration=24.0)
    host = run.host.elections
    ticks: dict[int, list[float]] = {robot: [] for robot in run.agents}
    idle: list[tuple[int, float]] = []
    from test_election import counted_mail

    mail = counted_mail(host)  # what each elector's last look in its mail found
    seen = {}  # the membership it was last given

    def watch(robot: int) -> None:
        elector = run.agents[robot].role.elector
        tick = elector.tick

        def checked(t, members, score):
            follower, wake = elector.role != LEADER, elector.next_wake
            news, seen[robot] = members != seen.get(robot), members
            events = tick(t, members, score)
            if follower:
                ticks[robot].append(t)
                if not (mail[robot] or t >= wake or news):
                    idle.append((robot, t))
            return events

        elector.tick = checked

    for robot in run.agents:
        watch(robot)
    try:
        for _ in range(round(24.0 / sc.world.dt)):
            run.step()
    finally:
        run.close()
    assert idle == []  # nothing arrived, no deadline passed, no presence news: it was ticked anyway
    handover = [e for e in run.leadership.handovers.records if e["reason"] == "schedule"]
    assert handover, "relay hands the lead on at 20 s"
    for robot, times in ticks.items():  # the first leader leads from ~0.6 s to 20 s; followers sleep
        assert not [t for t in times if 2.0 <= t < 19.9], (robot, times)
