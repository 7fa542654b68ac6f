"""The formation error of a scenario against time, with and without the range-and-bearing correction.

Runs the scenario (``wedge`` by default) over a few seeds with ``follower.correction``
``none`` and ``range_bearing``, measures each follower's distance from its slot
around the leader's true pose at every leader sample (the run's formation
error, :func:`swarm.run.metrics.formation_errors`), and draws the median over the
seeds of the followers' mean, with the seeds' range as a band. It prints the mean
of the first and the last 15 s of each curve and its peak, and the same for each
rank (the followers at one distance from the leader's slot). ``docs/img/sensing_curve.png``
is its output for ``wedge``, seeds 11–13::

    python examples/formation_curve.py --out docs/img/sensing_curve.png

``--true-heading`` is a diagnostic, not something a brain can do: after each sample of
the stream the hosted followers' formation heading is set to the leader's true heading
(the followers must be hosted together: a scenario without leadership). What is left is
the error of everything but the formation's heading.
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


def curve(
    scenario: str, correction: str, seed: int, true_heading: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, e, rank)`` of one run: ``e`` ``(T, n)`` each robot's distance from its slot at each
    leader sample (NaN for the leader), ``rank`` ``(n,)`` each robot's distance from the first
    leader's slot, rounded to the centimetre."""
    sets = ["comms.transport=local", "output.log=false", "output.plot=false"]
    sets.append(f"follower.correction={correction}")
    run = Run(spec.load(scenario, sets), Path("unused"), seed=seed)
    try:
        if true_heading:
            _true_heading(run)
        for _ in range(round(run.scenario.duration / run.scenario.world.dt)):
            run.step()
        trace = run.trace
        err = formation_errors(trace.poses, trace.leaders, trace.offsets, trace.alive)
        rank = np.round(np.hypot(*(run.offsets - run.offsets[run.lead]).T), 2)
        return trace.t.copy(), err, rank
    finally:
        run.close()


def _true_heading(run: Run) -> None:
    """The diagnostic of ``--true-heading``: the hosted flock's heading is the leader's true one."""
    flock = run.flock
    if flock is None:
        raise SystemExit("--true-heading needs followers hosted together (a scenario without leadership)")
    record = flock._record

    def record_truly(t: float, position: np.ndarray) -> None:
        flock._heading = float(run.world.pose[run.lead, 2])  # what the slots are turned by
        record(t, position)

    flock._record = record_truly


def _means(t: np.ndarray, errors: np.ndarray) -> str:
    """The first and last 15 s and the peak of each seed's curve (rows of ``errors``)."""
    first, last = t <= t[0] + 15.0, t >= t[-1] - 15.0
    return (
        "first 15 s "
        + " / ".join(f"{e[first].mean():.3f}" for e in errors)
        + ", last 15 s "
        + " / ".join(f"{e[last].mean():.3f}" for e in errors)
        + ", peak "
        + " / ".join(f"{e.max():.3f}" for e in errors)
        + " m"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="wedge")
    parser.add_argument("--seeds", default="11,12,13", help="comma-separated")
    parser.add_argument("--out", type=Path, default=Path("formation_curve.png"))
    parser.add_argument("--true-heading", action="store_true", help="diagnostic: see the module's docstring")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.add_subplot()
    for colour, correction in zip(("C3", "C0"), CORRECTIONS, strict=True):
        runs = [curve(args.scenario, correction, seed, args.true_heading) for seed in seeds]
        length = min(len(t) for t, _, _ in runs)
        t = runs[0][0][:length]
        each = np.array([e[:length] for _, e, _ in runs])  # (seeds, T, n)
        errors = np.nanmean(each, axis=2)
        median = np.median(errors, axis=0)
        ax.fill_between(t, errors.min(axis=0), errors.max(axis=0), color=colour, alpha=0.2, lw=0)
        ax.plot(t, median, color=colour, label=f"follower.correction = {correction}")
        print(f"{correction} (seeds {args.seeds}): {_means(t, errors)}")
        rank = runs[0][2]
        for reach in np.unique(rank[rank > 0]):
            robots = np.flatnonzero(rank == reach)
            means = _means(t, each[..., robots].mean(axis=2))
            print(f"  {reach:.2f} m from the leader (robots {robots.tolist()}): {means}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("formation error [m] (followers' mean)")
    diagnostic = " (diagnostic: the leader's true heading)" if args.true_heading else ""
    ax.set_title(
        f"{args.scenario}: median over seeds {args.seeds}, band: their range{diagnostic}", fontsize=10
    )
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
