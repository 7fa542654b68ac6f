"""What a scenario tells each part: every robot's brain at boot, the log and the plots.

:func:`agent_configs` is the one place a brain's configuration is made from a
scenario, so that a robot boots the same in ``swarm run`` and in a
``swarm agent`` process; :func:`scene_of` lists what the log and the plots draw.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from agents.estimator import EstimatorConfig
from agents.leadership_score import SUITABILITY
from agents.pursuit import PursuitConfig
from agents.robot import AgentConfig
from agents.role import HandoverPolicy
from swarm.scenario.spec import Scenario, star_codec
from swarm.sim.kinematics import Fleet
from swarm.sim.plant import imu_config


def agent_configs(
    scenario: Scenario, fleet: Fleet, poses0: NDArray[np.float64], offsets: NDArray[np.float64]
) -> list[AgentConfig]:
    """What every robot's brain is told at boot: the same in-process and in a ``swarm agent`` process."""
    sc = scenario
    follow = sc.follower
    codec = star_codec(sc)
    slots = tuple((float(x), float(y)) for x, y in offsets)
    lead = sc.leadership
    robots = sc.expanded_robots()
    kinds = [r.kind for r in robots]
    # A robot with no wheel odometry (a person) fuses what it has: its accelerometer and gyro.
    modes = [
        "fused" if sc.estimator.mode == "odometry" and not r.odometry else sc.estimator.mode for r in robots
    ]
    policies = [
        HandoverPolicy(
            election=lead.election,
            rotate_every=lead.rotate_every,
            battery_low=lead.battery.low,
            goal=lead.goal,
            goal_margin=lead.goal_margin,
            suitability=SUITABILITY[kind],
        )
        if lead.enabled
        else None
        for kind in kinds
    ]
    return [
        AgentConfig(
            robot=i,
            leader=sc.leader.robot,
            swarm=sc.swarm,
            codec=codec,
            estimator=EstimatorConfig(modes[i], sc.estimator.calibrate_s),
            pursuit=PursuitConfig(
                lookahead_s=follow.lookahead_s,
                min_lookahead=follow.min_lookahead,
                gain=follow.gain,
                heading_gain=follow.heading_gain,
                max_speed=float(fleet.max_speed[i]),
                min_turning_radius=float(fleet.min_turning_radius[i]),
            ),
            period=imu_config(sc).period,
            start_pose=tuple(float(v) for v in poses0[i]),
            slots=slots,
            turn_with_leader=sc.formation.frame == "leader",
            key=sc.comms.key.encode() or None,
            keyframe_every=sc.comms.keyframe_every,
            handover=policies[i],
            correction_tau=follow.correction_tau if follow.correction == "range_bearing" else None,
            front_handover=sc.formation.handover == "front",
        )
        for i in range(len(poses0))
    ]


def scene_of(scenario: Scenario) -> tuple[list[dict], list[dict]]:
    """The obstacles and robots of a scenario as plain dicts, for the log and the plots."""
    obstacles = [
        {"kind": "circle", "x": o.x, "y": o.y, "radius": o.radius}
        if o.kind == "circle"
        else {"kind": "polygon", "vertices": [list(v) for v in o.vertices]}
        for o in scenario.world.obstacles
    ]
    robots = [
        {"id": i, "name": r.name or f"robot_{i}", "kind": r.kind, "radius": r.radius}
        for i, r in enumerate(scenario.expanded_robots())
    ]
    return obstacles, robots
