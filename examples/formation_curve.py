"""The formation error of a scenario against time, with and without the range-and-bearing correction.

Runs the scenario (``wedge`` by default) over a few seeds with ``follower.correction``
``none`` and ``range_bearing``, measures each follower's distance from its slot
around the leader's true pose at every leader sample (the run's formation
error, :func:`swarm.run.metrics.formation_errors`), and draws the median over the
seeds of the followers' mean, with the seeds' range as a band. It prints the mean
of the first and the last 15 s of each curve. ``docs/img/sensing_curve.png`` is its
output for ``wedge``, seeds 11–13::

    python examples/formation_curve.py --out docs/img/sensing_curve.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from swarm.run.metrics import formation_errors
from swarm.run.runner import Run
from swarm.scenario import spec

CORRECTIONS = ("none", "range_bearing")


def curve(scenario: str, correction: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``(t, e)``: the followers' mean distance from their slots at each leader sample of one run."""
    sets = ["comms.transport=local", "output.log=false", "output.plot=false"]
    sets.append(f"follower.correction={correction}")
    run = Run(spec.load(scenario, sets), Path("unused"), seed=seed)
    try:
        for _ in range(round(run.scenario.duration / run.scenario.world.dt)):
            run.step()
        trace = run.trace
        err = formation_errors(trace.poses, trace.leaders, trace.offsets, trace.alive)
        return trace.t.copy(), np.nanmean(err, axis=1)
    finally:
        run.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="wedge")
    parser.add_argument("--seeds", default="11,12,13", help="comma-separated")
    parser.add_argument("--out", type=Path, default=Path("formation_curve.png"))
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.add_subplot()
    for colour, correction in zip(("C3", "C0"), CORRECTIONS, strict=True):
        runs = [curve(args.scenario, correction, seed) for seed in seeds]
        length = min(len(t) for t, _ in runs)
        t = runs[0][0][:length]
        errors = np.array([e[:length] for _, e in runs])
        median = np.median(errors, axis=0)
        ax.fill_between(t, errors.min(axis=0), errors.max(axis=0), color=colour, alpha=0.2, lw=0)
        ax.plot(t, median, color=colour, label=f"follower.correction = {correction}")
        first, last = t <= t[0] + 15.0, t >= t[-1] - 15.0
        print(
            f"{correction}: mean over the first 15 s "
            + " / ".join(f"{e[first].mean():.3f}" for e in errors)
            + " m, over the last 15 s "
            + " / ".join(f"{e[last].mean():.3f}" for e in errors)
            + f" m (seeds {args.seeds})"
        )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("formation error [m] (followers' mean)")
    ax.set_title(f"{args.scenario}: median over seeds {args.seeds}, band: their range", fontsize=10)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
