"""Figures, drawn headless with matplotlib's object API (no pyplot, no GUI backend).

The simulation never imports this module; only the commands that write
figures do.
"""

from __future__ import annotations

import sys
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon
from numpy.typing import NDArray

from agents.reconstruct import normalise_axes


def plot_path(path: NDArray[np.float64], out: str | Path, title: str, unit: str) -> None:
    """Draw one reconstructed path with its start and end marked."""
    fig = Figure(figsize=(6, 5), layout="constrained")
    ax = fig.add_subplot()
    _draw(ax, path, "reconstruction", "C0")
    ax.plot(*path[0], "go", label="start")
    ax.plot(*path[-1], "rs", label="end")
    _style(ax, title, unit)
    fig.savefig(out, dpi=120)


def plot_reproduction(
    name: str,
    truth: NDArray[np.float64],
    velocity: NDArray[np.float64],
    paper: NDArray[np.float64],
    ours: NDArray[np.float64],
    out: str | Path,
    ours_label: str = "ours (shaped)",
) -> None:
    """One pattern as the paper's Figs. 4–7 show it, plus what Algorithm 1 really draws.

    Panels: the ideal path; ours over it; the paper's reconstruction over it;
    the paper's reconstruction over the normalised velocity curve (hodograph).
    """
    fig = Figure(figsize=(16, 4.2))
    axes = fig.subplots(1, 4)
    _fixed_margins(fig, 4.2)
    draw_reproduction_row(axes, name, truth, velocity, paper, ours, ours_label)
    fig.savefig(out, dpi=110)


def plot_reproduction_grid(rows: list[dict], out: str | Path) -> None:
    """All patterns, one row each, for the README."""
    height = 4.0 * len(rows)
    fig = Figure(figsize=(16, height))
    axes = fig.subplots(len(rows), 4, squeeze=False)
    _fixed_margins(fig, height)
    for ax_row, row in zip(axes, rows, strict=True):
        draw_reproduction_row(ax_row, **row)
    fig.savefig(out, dpi=80)


def _fixed_margins(fig: Figure, height_in: float) -> None:
    """Margins for rows of four square-ish panels, in inches: what constrained layout found for them.

    Fixed rather than constrained: these figures' layout never changes, and
    constrained layout measures every tick label first, a third of the drawing.
    """
    fig.subplots_adjust(
        left=0.045,
        right=0.99,
        bottom=0.55 / height_in,
        top=1 - 0.35 / height_in,
        wspace=0.25,
        hspace=1.0 / 4.0,
    )


def draw_reproduction_row(axes, name, truth, velocity, paper, ours, ours_label="ours (shaped)") -> None:
    """Fill four axes with one pattern's comparison (see :func:`plot_reproduction`)."""
    ideal = normalise_axes(truth - truth[0])
    hodo = normalise_axes(velocity - velocity[0])
    _draw(axes[0], ideal, "ideal path", "k")
    _style(axes[0], f"{name}: ideal path", "normalised")
    _draw(axes[1], ideal, "ideal path", "0.7")
    _draw(axes[1], normalise_axes(ours - ours[0]), ours_label, "C0")
    _style(axes[1], f"{name}: {ours_label}", "normalised")
    _draw(axes[2], ideal, "ideal path", "0.7")
    _draw(axes[2], paper, "paper (Algorithm 1)", "C3")
    _style(axes[2], f"{name}: paper vs path", "normalised")
    _draw(axes[3], hodo, "velocity curve", "0.7")
    _draw(axes[3], paper, "paper (Algorithm 1)", "C3")
    _style(axes[3], f"{name}: paper vs velocity", "normalised")


def _draw(ax: Axes, path: NDArray[np.float64], label: str, color: str) -> None:
    ax.plot(path[:, 0], path[:, 1], color=color, lw=1.4, label=label)


def _style(ax: Axes, title: str, unit: str) -> None:
    ax.set_title(title, fontsize=10)
    ax.set_xlabel(f"x [{unit}]")
    ax.set_ylabel(f"y [{unit}]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7, loc="lower right")


def draw_world(ax: Axes, arena: tuple[float, float], obstacles: list[dict]) -> None:
    """The arena's walls and its obstacles, as every figure of a run draws them."""
    w, h = arena
    ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], color="0.3", lw=1.5)
    for o in obstacles:
        if o["kind"] == "circle":
            ax.add_patch(Circle((o["x"], o["y"]), o["radius"], color="0.75"))
        else:
            ax.add_patch(Polygon(o["vertices"], closed=True, color="0.75"))


LEGEND_ROBOTS = 10
"""Most robots a run's plot names one by one in its legend."""


def plot_run(
    out: str | Path,
    title: str,
    arena: tuple[float, float],
    obstacles: list[dict],
    robots: list[dict],
    poses: NDArray[np.float64],
    leader: int,
    references: dict[int, NDArray[np.float64]],
    leaders: NDArray[np.int64] | None = None,
    handovers: list[dict] | None = None,
) -> None:
    """The trajectories of a run: every robot's path, the leader's thick, and the followers' references.

    Args:
        out: PNG path.
        title: figure title.
        arena: ``(width, height)``, metres.
        obstacles: ``{"kind": "circle", "x", "y", "radius"}`` or ``{"kind": "polygon", "vertices"}``.
        robots: ``{"id", "name", "kind"}`` per robot, in row order.
        poses: ``(T, n, 3)`` poses over time.
        leader: the leader's row (when leadership does not move).
        references: per follower row, its latest reference ``(m, 2)`` (its slot on the reconstructed path).
        leaders: ``(T,)`` who led at each pose, when leadership moves: each robot's time as leader is
            drawn thick in its colour, and every handover is marked with its term.
        handovers: ``metrics.json``'s ``leadership.handovers``, one per marked handover: each mark
            then says its reason and its transient.
    """
    fig = Figure(figsize=(8, 7), layout="constrained")
    ax = fig.add_subplot()
    draw_world(ax, arena, obstacles)
    xs, ys = poses[..., 0], poses[..., 1]
    if leaders is None:
        leaders = np.full(len(poses), leader)
    # Up to ten robots, a colour and a legend line each; more, a colour map by id and a legend of
    # kinds and roles (forty names would cover the plot, and ten colours would repeat).
    many = len(robots) > LEGEND_ROBOTS
    colours = matplotlib.colormaps["turbo"](np.linspace(0.05, 0.95, len(robots))) if many else None
    for i, robot in enumerate(robots):
        if many:
            color = colours[i]
        else:
            color = "k" if i == leader and len(set(leaders.tolist())) == 1 else f"C{i % 10}"
        ref = references.get(i)
        if ref is not None and len(ref):
            ax.plot(ref[:, 0], ref[:, 1], color=color, lw=0.9, ls="--", alpha=0.8)
        label = None if many else f"{robot['name']} ({robot['kind']})"
        ax.plot(xs[:, i], ys[:, i], color=color, lw=1.2, label=label)
        leading = np.where(leaders == i, 1.0, np.nan)
        ax.plot(xs[:, i] * leading, ys[:, i] * leading, color=color, lw=3.2, alpha=0.9)
        ax.plot(xs[0, i], ys[0, i], "o", color=color, ms=4)
    changes = np.flatnonzero(np.diff(leaders) != 0) + 1
    described = handovers is not None and len(handovers) == len(changes)
    for term, k in enumerate(changes, start=1):
        ax.plot(xs[k, leaders[k]], ys[k, leaders[k]], "*", color="k", ms=11)
        h = handovers[term - 1] if described else None
        ax.annotate(
            f"{term}: {h['reason']}, {h['transient_m']:+.2f} m" if h is not None else f"{term}",
            (xs[k, leaders[k]], ys[k, leaders[k]]),
            textcoords="offset points",
            xytext=(5, 5),
            fontsize=7 if described else 8,
            bbox={"boxstyle": "round,pad=0.15", "fc": "white", "alpha": 0.75, "lw": 0} if described else None,
        )
    if many:
        kinds = Counter(robot["kind"] for robot in robots)
        ax.plot([], [], color="0.4", lw=1.2, label=f"{len(robots)} robots, coloured by id (turbo, 0 blue)")
        for kind, count in sorted(kinds.items()):
            ax.plot([], [], ls="", label=f"{count} {kind}")
    ax.plot([], [], color="0.4", lw=3.2, label="while leading")
    ax.plot([], [], color="0.4", ls="--", label="reference from symbols")
    if len(changes):
        ax.plot([], [], "k*", ms=9, label="handover (new leader)")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    # Frame the robots, not the whole arena: a swarm may use a corner of a big one.
    pad = 2.0
    lo_x, hi_x = float(np.nanmin(xs)) - pad, float(np.nanmax(xs)) + pad
    lo_y, hi_y = float(np.nanmin(ys)) - pad, float(np.nanmax(ys)) + pad
    side = max(hi_x - lo_x, hi_y - lo_y)
    cx, cy = (lo_x + hi_x) / 2, (lo_y + hi_y) / 2
    ax.set_xlim(cx - side / 2, cx + side / 2)
    ax.set_ylim(cy - side / 2, cy + side / 2)
    ax.set_aspect("equal", adjustable="box")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7, loc="upper left")
    fig.savefig(out, dpi=110)


GIF_SIZE_IN = 5.0
"""The animation's width and height, inches (at 100 dpi: 500 × 500 pixels)."""


def swarm_extent(
    poses: NDArray[np.float64], arena: tuple[float, float], margin: float
) -> tuple[tuple[float, float], tuple[float, float]]:
    """A square view of everywhere the swarm went, ``margin`` metres round it, within the arena's walls.

    >>> swarm_extent(np.array([[[2.0, 3.0, 0.0], [4.0, 3.0, 0.0]]]), (10.0, 10.0), 1.0)
    ((1.0, 5.0), (1.0, 5.0))
    """
    xy = poses[..., :2].reshape(-1, 2)
    low = np.maximum(xy.min(axis=0) - margin, -0.5)
    high = np.minimum(xy.max(axis=0) + margin, np.asarray(arena) + 0.5)
    half = float((high - low).max()) / 2
    start = (low + high) / 2 - half
    # Squared up, the view may poke past a wall: slide it back in where the arena is wide enough.
    start = np.clip(start, -0.5, np.maximum(np.asarray(arena) + 0.5 - 2 * half, -0.5))
    x, y = (float(v) for v in start)
    return (x, x + 2 * half), (y, y + 2 * half)


def animate_run(
    out: str | Path,
    arena: tuple[float, float],
    obstacles: list[dict],
    robots: list[dict],
    t: NDArray[np.float64],
    poses: NDArray[np.float64],
    leaders: NDArray[np.int64],
    alive: NDArray[np.bool_] | None = None,
    fps: int = 10,
    progress: bool = False,
) -> None:
    """An animation of the robots moving, framed on the swarm, the leader of the moment ringed.

    The format is ``out``'s suffix: ``.gif`` (Pillow, always there) or ``.mp4``
    (H.264 through the ffmpeg that the ``imageio-ffmpeg`` wheel carries, the
    ``video`` extra: a tenth of the GIF's size, and players can seek in it).
    ``poses`` is ``(T, n, 3)`` at times ``t``, ``leaders`` the leader at each
    (``-1``: none), ``alive`` ``(T, n)`` (a crashed robot is drawn grey).
    """
    out = Path(out)
    writers = {".gif": _write_gif, ".mp4": _write_mp4}
    write = writers.get(out.suffix.lower())
    if write is None:
        raise ValueError(f"{out}: an animation is written as .gif or .mp4, not {out.suffix or 'no suffix'!r}")
    frames = _frames(out.name, arena, obstacles, robots, t, poses, leaders, alive, fps, progress)
    write(out, frames, fps)


def mp4_encoder() -> str:
    """The ffmpeg executable inside the ``imageio-ffmpeg`` wheel (no system ffmpeg needed).

    Raises:
        ModuleNotFoundError: imageio-ffmpeg is not installed; the message names the extra.
    """
    try:
        import imageio_ffmpeg
    except ImportError:
        raise ModuleNotFoundError(
            "MP4 needs imageio-ffmpeg, which brings ffmpeg: install the video extra, pip install '.[video]'",
            name="imageio_ffmpeg",
        ) from None
    return imageio_ffmpeg.get_ffmpeg_exe()


def _write_gif(out: Path, frames: Iterator[NDArray[np.uint8]], fps: int) -> None:
    from PIL import Image

    images = [
        Image.fromarray(frame).quantize(colors=64, method=Image.Quantize.FASTOCTREE) for frame in frames
    ]
    images[0].save(out, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)


def _write_mp4(out: Path, frames: Iterator[NDArray[np.uint8]], fps: int) -> None:
    mp4_encoder()  # before the first frame is drawn: a missing extra fails at once
    import imageio_ffmpeg

    first = next(frames)
    height, width = first.shape[:2]
    # yuv420p (what every player decodes) needs even sides; 2, not ffmpeg's 16, so the frame is never resized.
    writer = imageio_ffmpeg.write_frames(
        str(out), (width, height), fps=fps, codec="libx264", pix_fmt_out="yuv420p", macro_block_size=2
    )
    writer.send(None)
    try:
        writer.send(first)
        for frame in frames:
            writer.send(frame)
    finally:
        writer.close()


def _frames(
    name: str,
    arena: tuple[float, float],
    obstacles: list[dict],
    robots: list[dict],
    t: NDArray[np.float64],
    poses: NDArray[np.float64],
    leaders: NDArray[np.int64],
    alive: NDArray[np.bool_] | None,
    fps: int,
    progress: bool,
) -> Iterator[NDArray[np.uint8]]:
    """The animation's frames, ``H×W×3`` RGB, at ``fps`` of simulated time.

    The view is the square round everywhere the swarm went, robots at their true
    size, each with its last 5 s of track. The world is drawn once; each frame
    redraws only what moves (blitting) and is handed on as pixels, so a frame
    costs milliseconds, not a full figure's redraw.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    n = poses.shape[1]
    radius = np.array([r["radius"] for r in robots])
    alive = np.ones((len(t), n), dtype=bool) if alive is None else alive
    fig = Figure(figsize=(GIF_SIZE_IN, GIF_SIZE_IN), dpi=100)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.12, 0.1, 0.84, 0.82))
    draw_world(ax, arena, obstacles)
    (x0, x1), (y0, y1) = swarm_extent(poses, arena, margin=float(radius.max()) + 1.0)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    cmap = matplotlib.colormaps["tab10" if n <= 10 else "turbo"]
    colours = cmap(np.arange(n) % 10 if n <= 10 else np.linspace(0, 1, n))
    # Marker sizes are in points²: a robot's diameter in metres, as points on this axes.
    points_per_m = ax.get_window_extent().width * 72 / fig.dpi / (x1 - x0)
    sizes = (2 * radius * points_per_m) ** 2
    tracks = LineCollection([], colors=colours, linewidths=1, alpha=0.6, animated=True)
    ax.add_collection(tracks)
    dots = ax.scatter(poses[0, :, 0], poses[0, :, 1], s=sizes, c=colours, animated=True, zorder=3)
    ring = ax.scatter([], [], facecolors="none", edgecolors="k", lw=2, animated=True, zorder=4)
    label = ax.set_title("", animated=True)
    ax.legend(
        handles=[
            Line2D([], [], ls="", marker="o", mfc="none", mec="k", mew=2, ms=11, label="leader"),
            Line2D([], [], ls="", marker="o", color="0.6", label="crashed"),
        ],
        loc="upper right",
        fontsize=8,
    )
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    step = max(1, round(len(t) / max(1.0, (t[-1] - t[0]) * fps)))
    frames = range(0, len(t), step)
    history = max(1, round(5.0 / max((t[-1] - t[0]) / max(len(t) - 1, 1), 1e-9)))
    grey = np.array([0.6, 0.6, 0.6, 1.0])
    for done, k in enumerate(frames):
        canvas.restore_region(background)
        tracks.set_segments([poses[max(0, k - history) : k + 1, i, :2] for i in range(n)])
        dots.set_offsets(poses[k, :, :2])
        dots.set_facecolors(np.where(alive[k][:, None], colours, grey))
        lead = int(leaders[k])
        ring.set_offsets(poses[k, [lead], :2] if lead >= 0 else np.zeros((0, 2)))
        ring.set_sizes(sizes[[lead]] * 2.5 if lead >= 0 else [])
        label.set_text(f"t = {t[k]:.1f} s" + (f", robot {lead} leads" if lead >= 0 else ", no leader"))
        for artist in (tracks, dots, ring):
            ax.draw_artist(artist)
        fig.draw_artist(label)
        yield np.ascontiguousarray(np.asarray(canvas.buffer_rgba())[..., :3])
        if progress and (done % 20 == 19 or done == len(frames) - 1):
            print(f"\r{name}: frame {done + 1}/{len(frames)}", end="", file=sys.stderr, flush=True)
    if progress:
        print(file=sys.stderr)


def plot_growth(out: str | Path, sizes: list[dict], title: str, elections: list[dict] | None = None) -> None:
    """Cost per swarm-step against N, the full tick beside the bare-physics floor, log–log.

    ``sizes`` are ``swarm bench sim``'s results, one per N, and ``elections``
    the same sizes with every robot's election running, if timed. A dotted line
    of slope one through the floor's first point shows what linear growth would be.
    """
    n = np.array([r["n"] for r in sizes], dtype=np.float64)
    full = np.array([1e6 / r["full"]["steps_per_s"] for r in sizes])
    floor = np.array([1e6 / r["floor"]["steps_per_s"] for r in sizes])
    fig = Figure(figsize=(6.5, 4.5), layout="constrained")
    ax = fig.add_subplot()
    ax.loglog(n, full, "o-", label="full tick (IMU, codec, reconstruction, tracking, bus, drive, physics)")
    if elections:
        m = np.array([r["n"] for r in elections], dtype=np.float64)
        cost = np.array([1e6 / r["full"]["steps_per_s"] for r in elections])
        ax.loglog(m, cost, "^-", color="C3", label="the same with every robot's election (a brain each)")
        for x, y in zip(m, cost, strict=True):
            ax.annotate(f"{1e6 / y:,.0f}/s", (x, y), textcoords="offset points", xytext=(4, 6), fontsize=8)
    ax.loglog(n, floor, "s--", label="floor: bare pymunk on the same bodies")
    ax.loglog(n, floor[0] * n / n[0], ":", color="grey", label="linear in N")
    for x, y in zip(n, full, strict=True):
        ax.annotate(f"{1e6 / y:,.0f}/s", (x, y), textcoords="offset points", xytext=(4, 6), fontsize=8)
    ax.set_xlabel("robots N")
    ax.set_ylabel("µs per swarm-step")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(out, dpi=120)
