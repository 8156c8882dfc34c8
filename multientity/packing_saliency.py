"""Saliency of a packing policy over an episode (the paper's Fig. "saliency"): record it, pick three
moments, draw it on the scene, and check the paper's observations against the numbers.

Saliency is :meth:`gee.ActorCritic.saliency`: for robot ``r`` and entity ``k`` of a category, the
Frobenius norm of the Jacobian of that category's GEE output (16 channels) w.r.t. the entity's
state, on the observation the network sees (normalised when the policy was trained so). A max-pool
passes gradient only to the entity that wins a channel, so an entity that wins no channel has
saliency exactly 0, and every real category has at least one entity with saliency > 0 (notebook 07).

Neighbour ``j`` of robot ``r`` in the observation is the ``j``-th other robot in index order
(``sim.navigation_obs.neighbors_batch``); :class:`SaliencyLog` maps it back to robot indices, so
``neighbors[t, r, i]`` is robot ``r``'s saliency for robot ``i`` (NaN on the diagonal).
"""

from __future__ import annotations

import numpy as np

from multientity.packing_eval import ContactLog, run_packing_batched

JOIN_WINDOW = 20          # decisions (2 s) before a robot joins another on a box


class SaliencyLog:
    """A ``before`` hook of :func:`multientity.packing_eval.run_packing_batched`: per episode and
    decision, the box saliency (R, B), the neighbour saliency (R, R) by robot index, the snapshot
    of the scene and the boxes in the site (B,), all before the decision is simulated."""

    def __init__(self, policy):
        self.policy = policy
        self.boxes, self.neighbors, self.snaps, self.inside = {}, {}, {}, {}

    def __call__(self, ks, batch, obs):
        x = self.policy.network_input(obs)
        sal = {c: self.policy.ac.saliency(x, c).astype(np.float64) for c in ("boxes", "neighbors")}
        slots = len(obs["local"]) // len(batch)
        for i, (k, env) in enumerate(zip(ks, batch)):
            R, B = env.n_agents, env.n_boxes
            rows = slice(i * slots, i * slots + R)
            nb = np.full((R, R), np.nan)
            for r in range(R):
                nb[r, [o for o in range(R) if o != r]] = sal["neighbors"][rows][r, :R - 1]
            self.boxes.setdefault(k, []).append(sal["boxes"][rows, :B])
            self.neighbors.setdefault(k, []).append(nb)
            self.snaps.setdefault(k, []).append(env.world.snapshot())
            self.inside.setdefault(k, []).append(env.in_site.copy())


def record(policy, env_kwargs: dict, episodes: int, seed: int):
    """Run seeded episodes (episode k: ``reset(seed=seed + k)``) in one batch with saliency and
    contacts. Returns a list of traces, one per episode: dicts with ``seed``, ``result`` (the
    episode dict of :func:`run_packing_batched`), ``boxes (T, R, B)``, ``neighbors (T, R, R)``,
    ``snaps`` (T snapshots), ``inside (T, B)`` before each decision, ``touch (T, R, B)`` bool
    contacts during each decision, ``dt`` (s)."""
    sal, contacts = SaliencyLog(policy), ContactLog()
    results, envs = run_packing_batched(env_kwargs, policy, episodes, seed, before=sal, after=contacts)
    return [{"seed": r["seed"], "result": r, "boxes": np.array(sal.boxes[k]),
             "neighbors": np.array(sal.neighbors[k]), "snaps": sal.snaps[k], "inside": np.array(sal.inside[k]),
             "touch": np.array(contacts.faces[k]) > 0, "dt": envs[k].dt} for k, r in enumerate(results)]


def join_events(trace, recent: int = 10):
    """Moments a robot joins another on a box: ``(t, i, j, b)`` with robot ``i`` starting to touch box
    ``b`` (outside the site) at decision ``t`` while robot ``j`` touched it within the last ``recent``
    decisions (1 s). Each robot's first join per box only."""
    touch, inside = trace["touch"], trace["inside"]
    T, R, B = touch.shape
    seen, events = set(), []
    for t in range(1, T):
        for i in range(R):
            for b in range(B):
                if touch[t, i, b] and not touch[t - 1, i, b] and not inside[t, b] and (i, b) not in seen:
                    partners = [j for j in range(R) if j != i and touch[max(0, t - recent):t, j, b].any()]
                    if partners:
                        seen.add((i, b))
                        events.append((t, i, partners[0], b))
    return events


def last_box_phase(trace):
    """``(t, b)``: the first decision at which all boxes but ``b`` are in the site (None if never,
    or with a single box)."""
    inside = trace["inside"]
    B = inside.shape[1]
    if B < 2:
        return None
    for t in range(len(inside)):
        if inside[t].sum() == B - 1:
            return t, int(np.flatnonzero(~inside[t])[0])
    return None


def choose_moments(trace):
    """Three decisions like the paper's panels, in time order: 1 s in; the first time a robot joins
    another on a box (else halfway to the next); the first decision with all boxes but one in the site
    (else two thirds of the episode). Returns ``([t, t, t], [label, label, label])``."""
    T = len(trace["inside"])
    tA = min(10, T - 1)
    last, joins = last_box_phase(trace), [e for e in join_events(trace) if e[0] > tA]
    tC, lC = (last[0], "all boxes but one in the site") if last else (max(tA, 2 * T // 3), "two thirds in")
    if joins and joins[0][0] != tC:
        tB, lB = joins[0][0], f"robot {joins[0][1]} joins robot {joins[0][2]} on box {joins[0][3]}"
    else:
        tB, lB = (tA + tC) // 2, "halfway"
    ts, labels = zip(*sorted([(tA, "the beginning"), (tB, lB), (tC, lC)]))
    return list(ts), list(labels)


def _share(x):
    s = np.nansum(x)
    return x / s if s > 0 else x * np.nan


def check_observations(trace) -> dict:
    """The paper's saliency observations on one episode, as numbers (see :func:`observation_lines`).

    ``joins``: per join event (t, i, j, b), over the :data:`JOIN_WINDOW` decisions before it, the
    fraction in which robot ``j`` is robot ``i``'s most salient neighbour (``top_neighbor``), in
    which ``j`` is also its nearest neighbour (``nearest``), and in which box ``b`` is its most
    salient box (``top_box``); ``chance`` = 1 / (R - 1). ``last_box``: from the first decision with
    all boxes but one in the site to the end, per robot, the fraction of decisions in which the
    last box is the most salient box and its share of the robot's box saliency, against the
    same share over the 2 s before (``share_before``). ``touching``: over all decisions in which a
    robot touches exactly one box outside the site, the fraction in which that box is its most
    salient one.
    """
    boxes, nbs, snaps, touch, inside = (trace[k] for k in ("boxes", "neighbors", "snaps", "touch", "inside"))
    T, R, B = boxes.shape
    out = {"seed": trace["seed"], "robots": R, "boxes": B, "decisions": T, "joins": [], "last_box": None,
           "touching": None}
    for t, i, j, b in join_events(trace):
        w = range(max(0, t - JOIN_WINDOW), t)
        if not len(w) or R < 2:
            continue
        dist = [np.where(np.arange(R) == i, np.inf, np.hypot(*(snaps[s]["robot_pos"] - snaps[s]["robot_pos"][i]).T))
                for s in w]
        out["joins"].append({
            "t_s": t * trace["dt"], "robot": i, "partner": j, "box": b, "window_s": len(w) * trace["dt"],
            "top_neighbor": float(np.mean([np.nanargmax(nbs[s, i]) == j for s in w])),
            "nearest": float(np.mean([np.argmin(d) == j for d in dist])),
            "top_box": float(np.mean([np.argmax(boxes[s, i]) == b for s in w])),
            "chance": 1.0 / (R - 1)})
    last = last_box_phase(trace)
    if last is not None:
        t0, b = last
        before = range(max(0, t0 - JOIN_WINDOW), t0)
        out["last_box"] = {
            "t_s": t0 * trace["dt"], "box": b, "phase_s": (T - t0) * trace["dt"], "chance": 1.0 / B,
            "top": [float(np.mean(np.argmax(boxes[t0:, r], axis=1) == b)) for r in range(R)],
            "share": [float(np.mean([_share(boxes[s, r])[b] for s in range(t0, T)])) for r in range(R)],
            "share_before": [float(np.mean([_share(boxes[s, r])[b] for s in before])) if len(before) else None
                             for r in range(R)]}
    hits = [np.argmax(boxes[t, r]) == np.flatnonzero(touch[t, r])[0]
            for t in range(T) for r in range(R)
            if touch[t, r].sum() == 1 and not inside[t, np.flatnonzero(touch[t, r])[0]]]
    if hits:
        out["touching"] = {"decisions": len(hits), "top_box": float(np.mean(hits)), "chance": 1.0 / B}
    return out


def observation_lines(c: dict) -> list[str]:
    """Markdown sentences, one per observation, written from the numbers of :func:`check_observations`."""
    L = []
    if not c["joins"]:
        L.append("- *A robot attends to a neighbour before joining it on a box*: no robot joined another on a "
                 "box in this episode (no robot started touching a box another robot had touched within 1 s), "
                 "so this cannot be checked here.")
    for e in c["joins"]:
        held = e["top_neighbor"] > 0.5 and e["top_neighbor"] > e["chance"]
        L.append(f"- *A robot attends to a neighbour before joining it on a box*: robot {e['robot']} joins robot "
                 f"{e['partner']} on box {e['box']} at t = {e['t_s']:.1f} s. In the {e['window_s']:.1f} s before, "
                 f"robot {e['partner']} is its most salient neighbour in {100 * e['top_neighbor']:.0f} % of the "
                 f"decisions (chance {100 * e['chance']:.0f} %; it is also its nearest neighbour in "
                 f"{100 * e['nearest']:.0f} %), and box {e['box']} its most salient box in "
                 f"{100 * e['top_box']:.0f} %: " + ("holds." if held else "does not hold here."))
    lb = c["last_box"]
    if lb is None:
        L.append("- *All attention moves to the last box*: the episode never had all boxes but one in the site, "
                 "so this cannot be checked here.")
    else:
        every = all(x > 0.5 for x in lb["top"])
        tops = ", ".join(f"{100 * x:.0f} %" for x in lb["top"])
        shares = ", ".join(f"{100 * s:.0f} %" + (f" ({100 * p:.0f} %)" if p is not None else "")
                           for s, p in zip(lb["share"], lb["share_before"]))
        L.append(f"- *All attention moves to the last box*: from t = {lb['t_s']:.1f} s all boxes but box "
                 f"{lb['box']} are in the site ({lb['phase_s']:.1f} s to the end). Box {lb['box']} is the most "
                 f"salient box of robots 0..{len(lb['top']) - 1} in {tops} of those decisions (chance "
                 f"{100 * lb['chance']:.0f} %); its share of each robot's box saliency is then {shares} (in brackets: "
                 "the 2 s before): " + ("holds for every robot." if every else
                               f"holds for {sum(x > 0.5 for x in lb['top'])} of {len(lb['top'])} robots."))
    tc = c["touching"]
    if tc is not None:
        L.append(f"- *Robots attend to the boxes they interact with*: in the {tc['decisions']} robot-decisions in "
                 f"which a robot touches one box outside the site, that box is its most salient box in "
                 f"{100 * tc['top_box']:.0f} % (chance {100 * tc['chance']:.0f} %).")
    return L


def summarize_observations(checks: list[dict]) -> dict:
    """The same numbers pooled over several episodes' :func:`check_observations`."""
    joins = [e for c in checks for e in c["joins"]]
    lbs = [c["last_box"] for c in checks if c["last_box"] is not None]
    touching = [c["touching"] for c in checks if c["touching"] is not None]
    mean = lambda xs: float(np.mean(xs)) if len(xs) else None          # noqa: E731
    return {"episodes": len(checks), "joins": len(joins),
            "join_top_neighbor": mean([e["top_neighbor"] for e in joins]),
            "join_nearest": mean([e["nearest"] for e in joins]),
            "join_top_box": mean([e["top_box"] for e in joins]),
            "join_held": sum(e["top_neighbor"] > 0.5 for e in joins),
            "last_box_episodes": len(lbs),
            "last_box_top": mean([x for lb in lbs for x in lb["top"]]),
            "last_box_share": mean([x for lb in lbs for x in lb["share"]]),
            "last_box_share_before": mean([x for lb in lbs for x in lb["share_before"] if x is not None]),
            "last_box_all_robots": sum(all(x > 0.5 for x in lb["top"]) for lb in lbs),
            "touching_top_box": mean([t["top_box"] for t in touching]),
            "touching_decisions": sum(t["decisions"] for t in touching)}


def draw_figure(trace, moments, labels, path, site_radius: float = 1.5):
    """The saliency figure: one panel per moment, the scene (``sim.render.draw``) with a line from each
    robot to each box (solid) and each neighbour (dashed) in the robot's colour, width and opacity
    proportional to the saliency normalised per robot and category at that moment. Written
    atomically to ``path`` (PNG). Returns the path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    from gee.checkpoint import atomic_path
    from sim.render import draw, robot_colour

    snaps = trace["snaps"]
    fig, axes = plt.subplots(1, len(moments), figsize=(5.2 * len(moments), 6.2))
    axes = np.atleast_1d(axes)
    R = trace["boxes"].shape[1]
    for ax, t, label in zip(axes, moments, labels):
        snap = snaps[t]
        ax.add_patch(plt.Circle((0.0, 0.0), site_radius, color="tab:green", alpha=0.25, zorder=1))
        draw(_NoWalls, ax, dict(snap, box_pos=np.zeros((0, 2)), box_yaw=np.zeros(0)))   # robots; boxes below
        for b, (q, th) in enumerate(zip(snap["box_pos"], snap["box_yaw"])):
            ax.add_patch(Rectangle(q - 0.25, 0.5, 0.5, angle=np.degrees(th), rotation_point="center",
                                   facecolor="0.85", edgecolor="k", lw=1, zorder=3))
            ax.annotate(str(b), q, color="k", ha="center", va="center", fontsize=7, zorder=7)
        for r in range(R):
            p = snap["robot_pos"][r]
            # boxes: a line to the box; neighbours: to halfway, so r -> i and i -> r do not overlap
            for targets, sal, style, reach in ((snap["box_pos"], trace["boxes"][t, r], "-", 1.0),
                                               (snap["robot_pos"], trace["neighbors"][t, r], "--", 0.5)):
                top = np.nanmax(sal) if np.isfinite(sal).any() else 0.0
                for q, s in zip(targets, sal):
                    if not np.isfinite(s) or top <= 0 or s / top < 0.02:
                        continue
                    w = s / top
                    e = p + reach * (q - p)
                    ax.plot([p[0], e[0]], [p[1], e[1]], style, color=robot_colour(r), lw=0.4 + 3.6 * w,
                            alpha=0.1 + 0.85 * w, zorder=6, solid_capstyle="butt", dash_capstyle="butt")
        for r, q in enumerate(snap["robot_pos"]):
            ax.annotate(str(r), q, color="white", ha="center", va="center", fontsize=7, weight="bold", zorder=7)
        pts = np.concatenate([snap["robot_pos"], snap["box_pos"], np.zeros((1, 2))])   # each panel its own view
        lo, hi = pts.min(0) - 2.0, pts.max(0) + 2.0
        c, half = (lo + hi) / 2, max((hi - lo).max() / 2, 3.0)
        ax.set_xlim(c[0] - half, c[0] + half)
        ax.set_ylim(c[1] - half, c[1] + half)
        ax.set_title(f"t = {t * trace['dt']:.1f} s: {label}\n{int(trace['inside'][t].sum())}/"
                     f"{trace['inside'].shape[1]} boxes in the site", fontsize=9)
        ax.set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    handles = [Line2D([], [], color=robot_colour(r), lw=2.5, label=f"robot {r}") for r in range(R)]
    handles += [Line2D([], [], color="k", ls="-", label="to a box (grey, numbered)"),
                Line2D([], [], color="k", ls="--", label="to a neighbour (drawn to halfway)")]
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.0), ncol=len(handles), fontsize=8,
               frameon=False)
    fig.suptitle(f"Packing saliency, seed {trace['seed']}: line width and opacity = saliency, normalised per "
                 "robot and category (its most salient box / neighbour is the widest)", fontsize=10)
    fig.tight_layout(rect=(0, 0.1, 1, 0.95))
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=90)
    finally:
        plt.close(fig)
    return path


class _NoWalls:
    """What :func:`sim.render.draw` reads of a World besides the snapshot: the packing floor has no walls."""
    walls = ()
