"""The errors of a run, split by where they come from.

Measured at every leader IMU sample ``t_k`` (10 Hz by default), in metres:

* ``estimation``: the leader's own estimate of its path against its true path,
  both in the leader's start frame: what the IMU and the estimator lose;
* ``codec``: a follower's reconstruction of the leader's path against the
  leader's own estimate: what the symbols lose (quantisation, lost messages);
* ``tracking``: the follower's position against the reference it is trying to
  follow (its slot on the reconstructed path): what its controller and its
  kinematics lose;
* ``end_to_end``: the follower's position against where its slot truly is
  (the leader's true position plus its offset, turned by the leader's true
  heading when the formation turns with the leader): what the user sees.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from agents.flock import FlockSeat
from agents.follower import FollowerBrain
from agents.formation import slot_positions
from swarm.scenario.spec import Scenario
from swarm.sim.world import World


def _stats(err: NDArray[np.float64]) -> dict[str, float]:
    if len(err) == 0:
        return {"rms_m": math.nan, "max_m": math.nan}
    return {"rms_m": float(np.sqrt(np.mean(err**2))), "max_m": float(np.max(err))}


def _norm(d: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.hypot(d[..., 0], d[..., 1])


def leader_frame(poses: NDArray[np.float64], origin: NDArray[np.float64]) -> NDArray[np.float64]:
    """Positions ``(T, 2)`` expressed in the frame of the pose ``origin`` (x, y, θ)."""
    c, s = math.cos(origin[2]), math.sin(origin[2])
    d = poses[:, :2] - origin[:2]
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)


def base_report(scenario: Scenario, status: str, world: World) -> dict:
    """What every ``metrics.json`` starts with: the run itself and its collisions."""
    return {
        "scenario": scenario.name,
        "seed": scenario.seed,
        "duration_s": scenario.duration,
        "simulated_s": world.t,
        "status": status,
        "collisions": {kind: int(count) for kind, count in world.collision_counts.items()},
        "collisions_per_robot": {kind: c.tolist() for kind, c in world.robot_collision_counts.items()},
    }


DROP_REASONS = (
    "malformed",
    "unauthenticated",
    "forged",
    "replayed",
    "stale_term",
    "wrong_sender",
    "wrong_kind",
    "bad_payload",
    "bad_attachment",
    "bad_marker",
    "unknown_robot",
    "unknown_presence",
)
"""Why a frame, a sample or a token is dropped (``docs/wire.md`` says what each means)."""


def dropped_report(robots: Mapping[int, Mapping[str, int]], shared: Mapping[str, int]) -> dict:
    """The ``dropped`` section of ``metrics.json``: what was refused, by reason, per robot and in all.

    ``robots`` maps each robot to its counts (every robot is listed, an empty
    mapping for one that dropped nothing); ``shared`` is what connections no
    single robot owns dropped (hosted followers' common one, the operator's or
    the world's).

    >>> dropped_report({0: {"forged": 2}, 1: {}}, {"unknown_presence": 10})["total"]
    {'forged': 2, 'unknown_presence': 10}
    """

    def ordered(counts: Mapping[str, int]) -> dict[str, int]:
        known = [r for r in DROP_REASONS if counts.get(r)]
        return {r: int(counts[r]) for r in known + sorted(set(counts) - set(DROP_REASONS)) if counts[r]}

    total: dict[str, int] = {}
    for counts in [*robots.values(), shared]:
        for reason, count in counts.items():
            total[reason] = total.get(reason, 0) + int(count)
    return {
        "total": ordered(total),
        "robots": {f"robot_{i}": ordered(robots[i]) for i in sorted(robots)},
        "shared": ordered(shared),
    }


def run_metrics(
    scenario: Scenario,
    status: str,
    lead: int,
    offsets: NDArray[np.float64],
    t: NDArray[np.float64],
    poses: NDArray[np.float64],
    estimate: NDArray[np.float64],
    followers: Sequence[FollowerBrain | FlockSeat],
    world: World,
) -> dict:
    """The ``metrics.json`` document of a run with one leader throughout (see the module docstring)."""
    report = base_report(scenario, status, world)
    report["leader"] = {"robot": lead}
    report["followers"] = {}
    if len(t) == 0:
        return report
    truth = poses[:, lead]
    truth_l0 = leader_frame(truth, poses[0, lead])
    report["leader"]["estimation"] = _stats(_norm(estimate - truth_l0))
    index = {round(tk, 9): k for k, tk in enumerate(t)}
    for brain in followers:
        rows = [index.get(round(tk, 9)) for tk in brain.times]
        keep = np.array([r is not None for r in rows], dtype=bool)
        k = np.array([r for r in rows if r is not None], dtype=np.int64)
        recon = np.array(brain.leader_path).reshape(-1, 2)[keep]
        reference = np.array(brain.reference).reshape(-1, 2)[keep]
        me = poses[k, brain.robot, :2]
        heading = truth[k, 2] if scenario.formation.frame == "leader" else np.full(len(k), truth[0, 2])
        slot = slot_positions(truth[k, :2], heading, offsets[brain.robot])
        report["followers"][f"robot_{brain.robot}"] = {
            "samples": len(k),
            "dropped_messages": brain.dropped,
            "missed_messages": brain.missed,
            "codec": _stats(_norm(recon - estimate[k])),
            "estimation": _stats(_norm(estimate[k] - truth_l0[k])),
            "tracking": _stats(_norm(me - reference)),
            "end_to_end": _stats(_norm(me - slot)),
        }
    per = report["followers"].values()
    report["summary"] = {
        f"{part}_rms_m": float(np.mean([f[part]["rms_m"] for f in per])) if per else math.nan
        for part in ("codec", "estimation", "tracking", "end_to_end")
    }
    return report


def odometry_report(truth: NDArray[np.float64], odometry: NDArray[np.float64], preset: str) -> dict:
    """How far each robot's own odometry strayed from where it truly was: ``(T, n, 3)`` both.

    This is the error every brain works with, the follower tracking its slot
    and a leader opening its stream alike; ``perfect`` odometry has none.
    """
    err = _norm(odometry[..., :2] - truth[..., :2])
    robots = {f"robot_{i}": _stats(err[:, i]) for i in range(err.shape[1])}
    return {
        "preset": preset,
        "rms_m": float(np.sqrt(np.mean(err**2))),
        "final_max_m": float(err[-1].max()),
        "robots": robots,
    }


def formation_errors(
    poses: NDArray[np.float64],
    leaders: NDArray[np.int64],
    slots: NDArray[np.float64],
    alive: NDArray[np.bool_],
) -> NDArray[np.float64]:
    """``(T, n)`` each robot's distance from its slot around whoever led then (NaN: the leader, the down).

    ``slots`` ``(T, n, 2)`` are the robots' slots in the formation's frame; robot
    ``i``'s slot is ``o_i − o_L`` in the frame of the leader's true pose.
    """
    rows = np.arange(len(leaders))
    lead_pose = poses[rows, leaders]
    offsets = slots - slots[rows, leaders][:, None, :]
    c, s = np.cos(lead_pose[:, 2])[:, None], np.sin(lead_pose[:, 2])[:, None]
    slot_x = lead_pose[:, 0, None] + c * offsets[..., 0] - s * offsets[..., 1]
    slot_y = lead_pose[:, 1, None] + s * offsets[..., 0] + c * offsets[..., 1]
    err = np.hypot(poses[..., 0] - slot_x, poses[..., 1] - slot_y)
    follower = alive.copy()
    follower[rows, leaders] = False
    return np.where(follower, err, np.nan)


def handover_transients(
    t: NDArray[np.float64], mean: NDArray[np.float64], handovers: list[dict], window_s: float, margin: float
) -> list[dict]:
    """What each handover cost the formation.

    ``before`` is the mean formation error at the last sample before the
    handover; the transient is the peak in the ``window_s`` after it, less
    ``before``; the recovery time is how long after the handover the error is
    back within ``margin`` of ``before`` after that peak (``None`` if it is not
    before the next handover or the end).
    """
    out = []
    starts = [h["t"] for h in handovers] + [math.inf]
    valid = ~np.isnan(mean)
    for h, end in zip(handovers, starts[1:], strict=True):
        earlier = np.flatnonzero(valid & (t < h["t"]))
        after = valid & (t >= h["t"]) & (t < min(end, h["t"] + window_s))
        if not len(earlier) or not after.any():
            continue
        before = float(mean[earlier[-1]])
        tw, ew = t[after], mean[after]
        peak = int(np.argmax(ew))
        rest = valid & (t >= tw[peak]) & (t < end)
        back = np.flatnonzero(rest & (mean <= before + margin))
        out.append(
            {
                "t": h["t"],
                "term": h["term"],
                "robot": h["robot"],
                "from": h["from"],
                "reason": h["reason"],
                "before_m": before,
                "peak_formation_error_m": float(ew[peak]),
                "transient_m": float(ew[peak]) - before,
                "recovery_s": float(t[back[0]] - h["t"]) if len(back) else None,
            }
        )
    return out


def heading_step(
    t: NDArray[np.float64],
    poses: NDArray[np.float64],
    leaders: NDArray[np.int64],
    slots: NDArray[np.float64],
    counted: NDArray[np.bool_],
    at: float,
    old: int,
    new: int,
) -> dict[str, float]:
    """How far the new leader's heading is from the old one's at a handover, and what that alone costs.

    The formation error is measured in the frame of the leader's true pose. In
    a turn, robots at different slots head differently (each drives its own
    arc), so at a handover the frame turns by ``heading_step_deg`` even if no
    robot moves: a robot ``d`` from the new leader's slot is then
    ``2·sin(|Δθ|/2)·d`` off. ``heading_share_m`` is that, averaged over the
    robots counted just after the handover: the part of its transient that is
    the frame's turn, not a robot's motion.
    """
    # The first sample led by the new leader from ``at`` on (the sample at ``at`` itself may still be
    # the old one's), and the last the old leader led before it.
    led = np.flatnonzero((t >= at) & (leaders == new))
    before = np.flatnonzero(leaders[: led[0]] == old) if len(led) else led
    if not len(before):
        return {"heading_step_deg": math.nan, "heading_share_m": math.nan}
    after, last = int(led[0]), int(before[-1])
    step = float(np.angle(np.exp(1j * (poses[after, new, 2] - poses[last, old, 2]))))
    offsets = slots[after] - slots[after, new]
    reach = np.hypot(offsets[:, 0], offsets[:, 1])[counted[after]]
    share = float(np.mean(2.0 * math.sin(abs(step) / 2.0) * reach)) if reach.size else math.nan
    return {"heading_step_deg": math.degrees(step), "heading_share_m": share}


def rejoining(
    t: NDArray[np.float64], err: NDArray[np.float64], alive: NDArray[np.bool_], radius: float
) -> tuple[NDArray[np.bool_], list[dict]]:
    """Which robots are on their way back after a reboot, and how long each took to get back.

    A robot that comes back up (down at one sample, up at the next) rejoins
    from wherever it stopped; it is back in the formation at the first sample
    where it is within ``radius`` of its slot.

    Returns:
        ``(T, n)`` true while a robot is rejoining, and one record per reboot:
        ``robot``, ``t`` (the first sample up), ``rejoined_after_s`` (``None``: not by the end).
    """
    mask = np.zeros(err.shape, dtype=bool)
    records = []
    for k, i in zip(*np.nonzero(alive[1:] & ~alive[:-1]), strict=True):
        start = k + 1
        back = np.flatnonzero(err[start:, i] <= radius)
        end = start + back[0] if len(back) else len(t)
        mask[start:end, i] = True
        after = float(t[end] - t[start]) if len(back) else None
        records.append({"robot": int(i), "t": float(t[start]), "rejoined_after_s": after})
    return mask, records


def leadership_metrics(
    t: NDArray[np.float64],
    poses: NDArray[np.float64],
    leaders: NDArray[np.int64],
    slots: NDArray[np.float64],
    alive: NDArray[np.bool_],
    handovers: list[dict],
    window_s: float,
    margin: float,
    period: float,
    rejoin_m: float,
) -> dict:
    """Formation error around the leader of the moment, time as leader, and every handover's cost.

    The formation error is measured against the true pose of whoever led at
    each sample, over the robots in the formation: a robot rebooting after a
    crash is out of it until it is back within ``rejoin_m`` of its slot
    (:func:`rejoining`; ``formation_all`` counts it all the way). See
    :func:`handover_transients` for the handovers.
    """
    everyone = formation_errors(poses, leaders, slots, alive)
    away, rejoins = rejoining(t, everyone, alive, rejoin_m)
    err = np.where(away, np.nan, everyone)
    with np.errstate(invalid="ignore"):
        mean = np.nanmean(err, axis=1) if err.size else np.zeros(0)
        mean_all = np.nanmean(everyone, axis=1) if err.size else np.zeros(0)
    per_robot = {}
    for i in range(poses.shape[1]):
        e = err[:, i][~np.isnan(err[:, i])]
        per_robot[f"robot_{i}"] = {**_stats(e), "time_as_leader_s": float(np.sum(leaders == i) * period)}
    transients = [
        {**h, **heading_step(t, poses, leaders, slots, ~np.isnan(err), h["t"], h["from"], h["robot"])}
        for h in handover_transients(t, mean, handovers, window_s, margin)
    ]
    valid = mean[~np.isnan(mean)]
    worst = max((h["transient_m"] for h in transients), default=math.nan)
    return {
        "formation": _stats(valid),
        "formation_all": _stats(mean_all[~np.isnan(mean_all)]),
        "rejoins": rejoins,
        "robots": per_robot,
        "handovers": transients,
        "handover_worst_transient_m": worst,
        "terms": int(max((h["term"] for h in handovers), default=0)),
    }
