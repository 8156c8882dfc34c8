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


def draw(world, ax, snap=None, goals=None, reached=None, show_map=None, stride=1):
    """Draw a World's walls, robots (heading tick), boxes, ball and goal disks on a matplotlib Axes.

    ``goals (G, 2)`` m with ``reached (G,)`` bool are drawn as 0.5 m disks;
    ``show_map`` = a robot index draws that robot's local-map points.
    """
    from matplotlib.patches import Circle, Polygon, Rectangle
    snap = world.snapshot() if snap is None else snap
    for (x0, y0, x1, y1) in world.walls:
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.35"))
    if goals is not None:
        reached = np.zeros(len(goals), bool) if reached is None else reached
        for g, r in zip(goals, reached):
            ax.add_patch(Circle(g, 0.5, color="tab:green" if r else "tab:red", alpha=0.6))

    def box(c, yaw, w, h, **kw):
        corners = np.array([[w, h], [-w, h], [-w, -h], [w, -h]]) / 2
        ax.add_patch(Polygon(c + body_to_world(corners, np.full(4, yaw)), **kw))
    for k, (p, th) in enumerate(zip(snap["robot_pos"], snap["robot_yaw"])):
        box(p, th, *ROBOT_SIZE, color=f"C{k % 10}")
        ax.plot(*np.stack([p, p + 0.6 * np.array([np.cos(th), np.sin(th)])]).T, color="k", lw=1)
    for p, th in zip(snap["box_pos"], snap["box_yaw"]):
        box(p, th, 0.5, 0.5, color="tab:brown")
    if snap["ball_pos"] is not None:
        ax.add_patch(Circle(snap["ball_pos"], 0.25, color="orange"))
    if show_map is not None:
        r = int(show_map)
        occ = world.local_map(stride, snap["robot_pos"][r:r + 1], snap["robot_yaw"][r:r + 1])[0]
        pts = snap["robot_pos"][r] + body_to_world(local_map_offsets(stride), np.float64(snap["robot_yaw"][r]))
        ax.scatter(pts[..., 0][occ > 0], pts[..., 1][occ > 0], s=4, c="red")
        ax.scatter(pts[..., 0][occ == 0], pts[..., 1][occ == 0], s=2, c="tab:blue", alpha=0.4)
    ax.set_aspect("equal")


def save_gif(world, snaps, path, goals=None, reached_seq=None, fps=10, extent=None, title=None,
             max_frames=60, dpi=60):
    """Animate snapshots (list of :meth:`sim.world.World.snapshot` dicts, ``fps`` per second of sim time) into a GIF.

    ``reached_seq`` is a list (one per snapshot) of (G,) bool; ``extent`` =
    (xmin, ymin, xmax, ymax) of the view (default: around robots and goals).
    At most ``max_frames`` frames are drawn (evenly subsampled, played in real
    time). Written atomically (temp file + os.replace). Returns the path.
    """
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter
    if extent is None:
        pts = np.concatenate([s["robot_pos"] for s in snaps] + ([goals] if goals is not None else []))
        lo, hi = pts.min(0) - 3, pts.max(0) + 3
        extent = (lo[0], lo[1], hi[0], hi[1])
    fig, ax = plt.subplots(figsize=(5, 5))
    every = max(1, int(np.ceil(len(snaps) / max_frames)))
    ks = list(range(0, len(snaps), every))
    if ks[-1] != len(snaps) - 1:
        ks.append(len(snaps) - 1)

    def frame(k):
        ax.clear()
        draw(world, ax, snaps[k], goals, None if reached_seq is None else reached_seq[k])
        ax.set_xlim(extent[0], extent[2])
        ax.set_ylim(extent[1], extent[3])
        ax.set_title(f"{title + '  ' if title else ''}t = {k / fps:.1f} s")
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
