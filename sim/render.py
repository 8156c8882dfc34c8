"""Drawing a :class:`sim.world.World` with matplotlib: a frame, or an animated GIF of snapshots.

World frame throughout (x east, y north, m). matplotlib is imported only
when drawing, so the simulation never needs it.
"""

from __future__ import annotations

import os
import tempfile

import numpy as np

from .frames import body_to_world
from .world import ROBOT_SIZE, local_map_offsets


GOAL_EDGE, GOAL_FILL = "black", "gold"      # goals: outlined disks that fill when reached (no robot colour)
SOCCER_TEAMS = ("tab:blue", "tab:purple")   # soccer: the learning team, the opponents


def robot_colour(k):
    """Robot ``k``'s colour (matplotlib's tab10 without its green and red, kept for meaning)."""
    return ("C0", "C1", "C4", "C5", "C6", "C7", "C8", "C9")[k % 8]


def draw(world, ax, snap=None, goals=None, reached=None, show_map=None, stride=1, trails=None, colours=None,
         goal_radius=0.5, goal_colours=None):
    """Draw a World's walls, robots (heading tick), boxes, ball and goals on a matplotlib Axes.

    ``goals (G, 2)`` m with ``reached (G,)`` bool are drawn as ``goal_radius`` m disks,
    outlined while open and filled once reached; ``trails``: an optional
    ``(T, R, 2)`` array of each robot's recent positions (m, oldest first),
    drawn as a line that fades into the past; ``show_map`` = a robot index
    draws that robot's local-map points. ``colours``: one matplotlib colour
    per robot (default :func:`robot_colour`); ``goal_colours``: one per goal,
    drawn as a tinted disk of ``goal_radius`` m outlined in it (soccer's goals).
    Axes in metres, world frame.
    """
    from matplotlib.collections import LineCollection
    from matplotlib.colors import to_rgba
    from matplotlib.patches import Circle, Polygon, Rectangle
    snap = world.snapshot() if snap is None else snap
    for (x0, y0, x1, y1), stops in zip(world.walls, getattr(world, "wall_stops", ["all"] * len(world.walls))):
        # a wall the ball passes (soccer's slope for the ball) is drawn lighter, so the ball on it shows
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.75" if stops == "all_but_ball" else "0.35"))
    colour = robot_colour if colours is None else colours.__getitem__
    if goals is not None and goal_colours is not None:
        for g, c in zip(goals, goal_colours):
            ax.add_patch(Circle(g, goal_radius, facecolor=to_rgba(c, 0.2), edgecolor=c, lw=2, zorder=2))
    elif goals is not None:
        reached = np.zeros(len(goals), bool) if reached is None else reached
        for g, r in zip(goals, reached):
            ax.add_patch(Circle(g, goal_radius, facecolor=GOAL_FILL if r else "white", edgecolor=GOAL_EDGE, lw=1.5,
                                zorder=2))

    def box(c, yaw, w, h, **kw):
        corners = np.array([[w, h], [-w, h], [-w, -h], [w, -h]]) / 2
        ax.add_patch(Polygon(c + body_to_world(corners, np.full(4, yaw)), **kw))
    if trails is not None and len(trails) > 1:
        T = len(trails)
        for k in range(trails.shape[1]):
            seg = np.stack([trails[:-1, k], trails[1:, k]], axis=1)                # (T-1, 2, 2)
            rgba = np.tile(to_rgba(colour(k)), (T - 1, 1))
            rgba[:, 3] = np.linspace(0.05, 0.8, T - 1)                          # fades into the past
            ax.add_collection(LineCollection(seg, colors=rgba, linewidths=2, zorder=3))
    for k, (p, th) in enumerate(zip(snap["robot_pos"], snap["robot_yaw"])):
        ax.add_patch(Circle(p, 0.55, facecolor="none", edgecolor=colour(k), lw=1.2, zorder=4))
        box(p, th, *ROBOT_SIZE, color=colour(k), zorder=4)
        ax.plot(*np.stack([p, p + 0.6 * np.array([np.cos(th), np.sin(th)])]).T, color="k", lw=1, zorder=5)
    for p, th in zip(snap["box_pos"], snap["box_yaw"]):
        box(p, th, 0.5, 0.5, color="tab:brown", zorder=3)
    if snap["ball_pos"] is not None:
        ax.add_patch(Circle(snap["ball_pos"], 0.25, color="orange", zorder=3))
    if show_map is not None:
        r = int(show_map)
        occ = world.local_map(stride, snap["robot_pos"][r:r + 1], snap["robot_yaw"][r:r + 1])[0]
        pts = snap["robot_pos"][r] + body_to_world(local_map_offsets(stride), np.float64(snap["robot_yaw"][r]))
        ax.scatter(pts[..., 0][occ > 0], pts[..., 1][occ > 0], s=4, c="red")
        ax.scatter(pts[..., 0][occ == 0], pts[..., 1][occ == 0], s=2, c="tab:blue", alpha=0.4)
    ax.set_aspect("equal")


def _legend(ax, n_robots, goals, marks):
    from matplotlib.lines import Line2D
    if marks == "soccer":                   # goals[k] is defended by the team of colour SOCCER_TEAMS[k]
        h = [Line2D([], [], color=c, marker="s", ls="-", lw=2, ms=7, label=f"{name} (goal it defends: ring)")
             for name, c in zip(("learning team", "opponents"), SOCCER_TEAMS)]
        h.append(Line2D([], [], color="orange", marker="o", ls="none", ms=8, label="ball"))
        ax.legend(handles=h, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3, fontsize=8, frameon=False)
        return
    h = [Line2D([], [], color=robot_colour(k), marker="s", ls="-", lw=2, ms=7, label=f"robot {k} (trail)")
         for k in range(min(n_robots, 4))]
    if n_robots > 4:
        h.append(Line2D([], [], color="none", label=f"... {n_robots} robots"))
    if goals is not None and marks not in ("centroid", "packing"):
        h += [Line2D([], [], color=GOAL_EDGE, marker="o", mfc="white", ls="none", ms=9, label="goal (open)"),
              Line2D([], [], color=GOAL_EDGE, marker="o", mfc=GOAL_FILL, ls="none", ms=9, label="goal reached")]
    if marks == "packing":
        h += [Line2D([], [], color="tab:green", marker="o", alpha=0.4, ls="none", ms=11, label="packing site"),
              Line2D([], [], color="tab:brown", marker="s", ls="none", ms=8, label="box")]
    if marks == "centroid":
        h += [Line2D([], [], color="k", marker="+", ls="none", ms=12, mew=2, label="centroid"),
              Line2D([], [], color="crimson", marker="*", ls="none", ms=12, label="target")]
    ax.legend(handles=h, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=4, fontsize=8, frameon=False)


def save_gif(world, snaps, path, goals=None, reached_seq=None, fps=10, extent=None, title=None,
             max_frames=90, dpi=80, trail_s=3.0, marks=None, colours=None, goal_radius=0.5, goal_colours=None,
             t0_s=0.0):
    """Animate snapshots (list of :meth:`sim.world.World.snapshot` dicts, ``fps`` per second of sim time) into a GIF.

    ``reached_seq`` is a list (one per snapshot) of (G,) bool; ``extent`` =
    (xmin, ymin, xmax, ymax) of the view (default: around robots and goals).
    Each frame: 8 x 8.6 in at ``dpi`` (640 x 688 px by default), metres on the axes,
    the last ``trail_s`` seconds of each robot as a fading trail, a legend,
    and the clock and goals reached in the title. ``marks="centroid"`` draws
    the robots' centroid (+) and its target (``goals[0]``, a star) instead of
    goal disks; ``marks="soccer"`` a team legend (``colours``, ``goal_radius``,
    ``goal_colours`` as in :func:`draw`); ``marks="packing"`` the site
    (``goals[0]``, radius ``goal_radius`` m) as a green disk and the boxes
    inside it (centre within ``goal_radius``) counted in the title. At most ``max_frames`` frames
    (evenly subsampled, played in real time); the clock starts at ``t0_s`` s (a window of a longer
    recording). Written atomically (temp file + os.replace). Returns the path.
    """
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.patches import Circle
    if extent is None:
        pts = np.concatenate([s["robot_pos"] for s in snaps] + ([goals] if goals is not None else []))
        lo, hi = pts.min(0) - 3, pts.max(0) + 3
        extent = (lo[0], lo[1], hi[0], hi[1])
    half = max(extent[2] - extent[0], extent[3] - extent[1]) / 2      # square view: the map fills the
    cx, cy = (extent[0] + extent[2]) / 2, (extent[1] + extent[3]) / 2   # (square) axes, no empty bands
    extent = (cx - half, cy - half, cx + half, cy + half)
    fig, ax = plt.subplots(figsize=(8, 8.6))
    fig.subplots_adjust(left=0.09, right=0.97, top=0.95, bottom=0.14)     # room for the legend below
    every = max(1, int(np.ceil(len(snaps) / max_frames)))
    ks = list(range(0, len(snaps), every))
    if ks[-1] != len(snaps) - 1:
        ks.append(len(snaps) - 1)
    track = np.stack([s["robot_pos"] for s in snaps])                             # (S, R, 2)
    n_trail = max(2, int(round(trail_s * fps)))

    def frame(k):
        ax.clear()
        reached = None if reached_seq is None else reached_seq[k]
        if marks == "packing":
            ax.add_patch(Circle(goals[0], goal_radius, color="tab:green", alpha=0.3, zorder=1))
        draw(world, ax, snaps[k], None if marks in ("centroid", "packing") else goals, reached,
             trails=track[max(0, k - n_trail):k + 1], colours=colours, goal_radius=goal_radius,
             goal_colours=goal_colours)
        head = f"{title}   " if title else ""
        if marks == "centroid":
            c = snaps[k]["robot_pos"].mean(0)
            ax.plot(*c, marker="+", color="k", ms=14, mew=2.5, zorder=6)
            ax.plot(*goals[0], marker="*", color="crimson", ms=16, zorder=6)
            head += f"centroid error {np.linalg.norm(c - goals[0]):.2f} m   "
        elif marks == "packing":
            b = snaps[k]["box_pos"]
            n = int(np.count_nonzero(np.hypot(*(b - goals[0]).T) <= goal_radius))
            head += f"boxes in the site {n}/{len(b)}   "
        elif goals is not None and marks != "soccer":
            n = int(np.sum(reached)) if reached is not None else 0
            head += f"goals {n}/{len(goals)}   "
        ax.set_title(f"{head}t = {t0_s + k / fps:.1f} s")
        ax.set_xlim(extent[0], extent[2])
        ax.set_ylim(extent[1], extent[3])
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        _legend(ax, len(snaps[k]["robot_pos"]), goals, marks)
    anim = FuncAnimation(fig, frame, frames=ks)
    fd, tmp = tempfile.mkstemp(prefix=os.path.basename(str(path)) + ".", suffix=".tmp.gif",
                               dir=os.path.dirname(os.path.abspath(str(path))))
    os.close(fd)
    try:
        anim.save(tmp, writer=PillowWriter(fps=fps / every), dpi=dpi)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)           # mkstemp's 0600 -> what a plain open() gives
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
