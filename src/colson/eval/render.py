"""Pictures and animations of recorded episodes, in the style of the paper's qualitative figures.

Figures are built on ``matplotlib.figure.Figure`` with an Agg canvas rather than through ``pyplot``, so
rendering never switches the caller's backend or needs a display, and no figure outlives its call.

Colours: the robot is gold (CrowdNav's yellow), walls are black; with a companion target (``record.target
>= 0``) the target is red and every other pedestrian blue, as in the paper's companion figure; otherwise each
pedestrian has its own colour, as in the paper's wall-guidance figure.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import animation
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Polygon
from tqdm.auto import tqdm

from colson.eval import STILL_SUFFIXES
from colson.eval.records import EpisodeRecord
from colson.io import atomic_savefig
from colson.sim.state import CollisionKind, Outcome

ROBOT_COLOR = "gold"
ROBOT_EDGE = "0.15"
TARGET_COLOR = "tab:red"
OTHER_COLOR = "tab:blue"
WALL_COLOR = "black"
# tab10 without orange and olive, which read as the robot's gold, and without red, the target's colour.
_PALETTE = ("tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:gray", "tab:cyan")
_ANIMATION_DPI = 80


def _figure(figsize: tuple[float, float], layout: str | None = None) -> Figure:
    fig = Figure(figsize=figsize, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def _human_colors(record: EpisodeRecord) -> list[str]:
    n = record.human_pos.shape[1]
    if record.target >= 0:
        return [TARGET_COLOR if i == record.target else OTHER_COLOR for i in range(n)]
    return [_PALETTE[i % len(_PALETTE)] for i in range(n)]


def _mark_indices(record: EpisodeRecord, time_marks: float) -> list[int]:
    """State indices at t = 0, time_marks, 2 time_marks, ... and always the final state.

    The final state shows where and when the episode ended; it replaces the last regular mark when the two
    are less than half an interval apart, so that their circles do not pile up.
    """
    stride = max(1, int(round(time_marks / record.dt)))
    marks = list(range(0, record.steps + 1, stride))
    if marks[-1] != record.steps:
        if record.steps - marks[-1] < stride / 2 and len(marks) > 1:
            marks[-1] = record.steps
        else:
            marks.append(record.steps)
    return marks


def _default_title(record: EpisodeRecord) -> str:
    outcome = Outcome(record.outcome).name.lower()
    if record.outcome == Outcome.COLLISION and record.collision_kind != CollisionKind.NONE:
        outcome += f" ({CollisionKind(record.collision_kind).name.lower()})"
    return f"Case {record.case}: {outcome}, {record.time:.2f} s"


def _draw_walls(ax, record: EpisodeRecord) -> None:
    for poly in record.wall_polygons:
        poly = np.asarray(poly, dtype=np.float64)
        if len(poly) == 2:  # a thin wall: a line segment
            ax.plot(poly[:, 0], poly[:, 1], color=WALL_COLOR, lw=3, solid_capstyle="butt", zorder=1)
        else:
            ax.add_patch(Polygon(poly, closed=True, facecolor=WALL_COLOR, edgecolor=WALL_COLOR, zorder=1))


def _legend_handles(record: EpisodeRecord) -> list:
    handles = [
        Line2D([], [], color=ROBOT_COLOR, lw=2, marker="o", mfc=ROBOT_COLOR, mec=ROBOT_EDGE, label="robot"),
        Line2D([], [], ls="none", marker="s", ms=7, mfc="white", mec=ROBOT_EDGE, label="robot start"),
        Line2D([], [], ls="none", marker="*", ms=13, mfc=ROBOT_COLOR, mec=ROBOT_EDGE, label="robot goal"),
    ]
    n = record.human_pos.shape[1]
    if record.target >= 0:
        handles.append(Line2D([], [], color=TARGET_COLOR, marker="o", mfc="none", label="target pedestrian"))
        if n > 1:
            handles.append(Line2D([], [], color=OTHER_COLOR, marker="o", mfc="none", label="other pedestrians"))
    elif n:
        handles.append(Line2D([], [], color="0.4", marker="o", mfc="none", label="pedestrians"))
    if record.wall_polygons:
        handles.append(Patch(facecolor=WALL_COLOR, label="walls"))
    return handles


def _draw_episode(ax, record: EpisodeRecord, time_marks: float) -> None:
    """Walls, every path, circles at the marked times labelled with the time, start and goal."""
    if not time_marks > 0:
        raise ValueError(f"time_marks must be > 0 s; got {time_marks!r}")
    _draw_walls(ax, record)
    marks = _mark_indices(record, time_marks)
    for i, color in enumerate(_human_colors(record)):
        path = record.human_pos[:, i]  # (T+1, 2)
        ax.plot(path[:, 0], path[:, 1], color=color, lw=1, alpha=0.6, zorder=2)
        for t in marks:
            ax.add_patch(Circle(path[t], record.human_radius, facecolor="none", edgecolor=color, lw=1, zorder=3))
            ax.text(*path[t], f"{t * record.dt:g}", color=color, fontsize=6, ha="center", va="center", zorder=3)
    robot = record.robot_pos  # (T+1, 2)
    ax.plot(robot[:, 0], robot[:, 1], color=ROBOT_COLOR, lw=2, zorder=4)
    for t in marks:
        ax.add_patch(Circle(robot[t], record.robot_radius, facecolor=ROBOT_COLOR, edgecolor=ROBOT_EDGE, lw=0.8,
                            alpha=0.9, zorder=5))
        if t > 0:  # the start marker stands for t = 0
            ax.text(*robot[t], f"{t * record.dt:g}", color="black", fontsize=6, ha="center", va="center", zorder=6)
    ax.plot(*robot[0], ls="none", marker="s", ms=6, mfc="white", mec=ROBOT_EDGE, zorder=7)
    ax.plot(*record.goal, ls="none", marker="*", ms=15, mfc=ROBOT_COLOR, mec=ROBOT_EDGE, zorder=7)
    ax.set_aspect("equal", adjustable="box")
    ax.autoscale_view()
    ax.margins(0.05)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.2)


def _check_still(path: Path) -> Path:
    path = Path(path)
    if path.suffix.lower() not in STILL_SUFFIXES:
        raise ValueError(f"{path}: a picture's suffix must be one of {', '.join(STILL_SUFFIXES)}")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def render_trajectory(record: EpisodeRecord, path: Path, title: str | None = None,
                      time_marks: float = 2.0) -> Path:
    """Draw one episode's paths to an image file.

    Args:
        record: the episode.
        path: output file; ``.png``, ``.svg`` or ``.pdf`` picks the format.
        title: figure title; by default the case, the outcome and the episode time.
        time_marks: interval (s) between the agent circles, each labelled with its time (s). The final
            state is drawn too, so the picture shows where the episode ended.

    Returns:
        ``path``.
    """
    path = _check_still(path)
    fig = _figure((6.4, 6.0))
    ax = fig.subplots()
    _draw_episode(ax, record, time_marks)
    ax.set_title(_default_title(record) if title is None else title)
    # Outside the axes, so that it never hides a path.
    ax.legend(handles=_legend_handles(record), loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small",
              frameon=False)
    atomic_savefig(fig, path, dpi=150, bbox_inches="tight")
    return path


def render_side_by_side(records: Sequence[EpisodeRecord], titles: Sequence[str], path: Path,
                        time_marks: float = 2.0) -> Path:
    """Draw several episodes next to each other on shared axes, e.g. the same case without and with guidance.

    Args:
        records: the episodes, one panel each, left to right.
        titles: one panel title per record.
        path: output file; ``.png``, ``.svg`` or ``.pdf``.
        time_marks: interval (s) between the labelled agent circles.

    Returns:
        ``path``.
    """
    if not records or len(records) != len(titles):
        raise ValueError(f"need one title per record and at least one record; got {len(records)} records and "
                         f"{len(titles)} titles")
    path = _check_still(path)
    # Shared limits so that the panels compare at the same scale; the panel shape follows the scene's so that
    # equal axes do not leave wide gaps between narrow panels.
    ext = np.array([_extent(r, margin=0.4) for r in records])  # (R, 4): x0, x1, y0, y1
    x0, x1, y0, y1 = ext[:, 0].min(), ext[:, 1].max(), ext[:, 2].min(), ext[:, 3].max()
    ratio = float(np.clip((x1 - x0) / (y1 - y0), 0.4, 2.5))
    fig = _figure((len(records) * (5.0 * ratio + 0.8), 5.8))
    axes = np.atleast_1d(fig.subplots(1, len(records), sharex=True, sharey=True))
    for ax, record, title in zip(axes, records, titles):
        _draw_episode(ax, record, time_marks)
        ax.set_title(title)
    axes[0].set_xlim(x0, x1)
    axes[0].set_ylim(y0, y1)
    for ax in axes[1:]:
        ax.set_ylabel("")
    handles = {h.get_label(): h for r in records for h in _legend_handles(r)}
    fig.legend(handles=list(handles.values()), loc="lower center", ncol=len(handles), fontsize="small",
               frameon=False, bbox_to_anchor=(0.5, -0.02))
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    atomic_savefig(fig, path, dpi=150, bbox_inches="tight")
    return path


def _extent(record: EpisodeRecord, margin: float = 0.6) -> tuple[float, float, float, float]:
    points = [record.robot_pos, record.human_pos.reshape(-1, 2), record.goal[None]]
    points += [np.asarray(p, dtype=np.float64) for p in record.wall_polygons]
    allp = np.concatenate(points)
    lo, hi = allp.min(axis=0) - margin, allp.max(axis=0) + margin
    return lo[0], hi[0], lo[1], hi[1]


def animate(record: EpisodeRecord, path: Path, fps: int = 8, progress: bool = True) -> Path:
    """Write an animation of one episode: agents as circles with their trails, the time in the corner.

    GIF is written with matplotlib's PillowWriter and needs nothing outside Python. MP4 needs an ``ffmpeg``
    executable (on PATH, or matplotlib's ``animation.ffmpeg_path``); the Debian package ``ffmpeg`` or the
    ``imageio-ffmpeg`` wheel provides one. The last frame is held for one second so a looping GIF shows the
    outcome.

    Args:
        record: the episode; one frame per state, T+1 in all (at dt = 0.25 s and fps = 8, twice real time).
        path: output file, ``.gif`` or ``.mp4``.
        fps: frames per second of the file.
        progress: show a tqdm bar over the frames.

    Returns:
        ``path``.

    Raises:
        ValueError: another suffix.
        RuntimeError: ``.mp4`` without ffmpeg.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    elif suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise RuntimeError(f"{path}: writing MP4 needs ffmpeg, which was not found (install the ffmpeg "
                               "package, or pip install imageio-ffmpeg and set matplotlib's "
                               "rcParams['animation.ffmpeg_path'] to imageio_ffmpeg.get_ffmpeg_exe()); "
                               "or write a .gif, which needs nothing else")
        writer = animation.FFMpegWriter(fps=fps)
    else:
        raise ValueError(f"{path}: animation suffix must be .gif or .mp4")
    if not (isinstance(fps, int) and fps >= 1):
        raise ValueError(f"fps must be an integer >= 1; got {fps!r}")
    path.parent.mkdir(parents=True, exist_ok=True)

    x0, x1, y0, y1 = _extent(record)
    ratio = float(np.clip((x1 - x0) / (y1 - y0), 0.4, 2.5))
    fig = _figure((4.6 * ratio + 1.0, 5.8), layout="constrained")
    fig.set_dpi(_ANIMATION_DPI)
    ax = fig.subplots()
    _draw_walls(ax, record)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(_default_title(record))
    ax.grid(alpha=0.2)
    ax.plot(*record.robot_pos[0], ls="none", marker="s", ms=6, mfc="white", mec=ROBOT_EDGE, zorder=4)
    ax.plot(*record.goal, ls="none", marker="*", ms=15, mfc=ROBOT_COLOR, mec=ROBOT_EDGE, zorder=7)
    fig.legend(handles=_legend_handles(record), loc="outside lower center", ncol=3, fontsize="small",
               frameon=False)

    # Text (ticks, legend, title) is most of a frame's drawing cost and never changes: draw the static layer
    # once, at the output resolution, keep it as a background image and hide the artists that made it. The
    # layout is frozen so that the background stays aligned with the axes the moving agents are drawn in.
    fig.canvas.draw()
    background = np.asarray(fig.canvas.buffer_rgba()).copy()  # (H, W, 4)
    fig.set_layout_engine("none")
    for artist in [*ax.get_children(), *fig.legends]:
        artist.set_visible(False)
    fig.figimage(background, zorder=-1, origin="upper")

    colors = _human_colors(record)
    human_trails = [ax.plot([], [], color=c, lw=1, alpha=0.6, zorder=2)[0] for c in colors]
    humans = [ax.add_patch(Circle(record.human_pos[0, i], record.human_radius, facecolor="none", edgecolor=c,
                                  lw=1.5, zorder=3)) for i, c in enumerate(colors)]
    robot_trail = ax.plot([], [], color=ROBOT_COLOR, lw=2, zorder=4)[0]
    robot = ax.add_patch(Circle(record.robot_pos[0], record.robot_radius, facecolor=ROBOT_COLOR,
                                edgecolor=ROBOT_EDGE, zorder=5))
    clock = ax.text(0.02, 0.98, "", transform=ax.transAxes, ha="left", va="top", fontsize=10)

    def draw(t: int) -> None:
        for i, (trail, circle) in enumerate(zip(human_trails, humans)):
            trail.set_data(record.human_pos[: t + 1, i, 0], record.human_pos[: t + 1, i, 1])
            circle.center = record.human_pos[t, i]
        robot_trail.set_data(record.robot_pos[: t + 1, 0], record.robot_pos[: t + 1, 1])
        robot.center = record.robot_pos[t]
        end = f"  ({Outcome(record.outcome).name.lower()})" if t == record.steps else ""
        clock.set_text(f"t = {t * record.dt:.2f} s{end}")

    frames = list(range(record.steps + 1)) + [record.steps] * fps
    # Driving the writer directly costs one canvas draw per frame; FuncAnimation.save draws each frame twice.
    # Frames go to a temporary file beside the target, renamed over it once complete (an atomic write).
    tmp = path.with_name(f".{path.stem}.partial{path.suffix}")
    try:
        with writer.saving(fig, str(tmp), dpi=_ANIMATION_DPI):
            for t in tqdm(frames, desc=f"rendering {path.name}", unit="frame", disable=not progress):
                draw(t)
                writer.grab_frame()
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
