"""Learning curves of a training run (``progress.csv`` -> PNG)."""

from __future__ import annotations

import os

import numpy as np

from gee.checkpoint import atomic_path

from .run import read_csv


def smooth(values, window: int):
    """Trailing mean over the last ``window`` finite values (NaN where none yet): the line drawn over
    the raw curve. ``values`` (T,) -> (T,)."""
    v = np.asarray(values, float)
    ok = np.isfinite(v)
    c = np.concatenate([[0.0], np.cumsum(np.where(ok, v, 0.0))])
    n = np.concatenate([[0], np.cumsum(ok)])
    lo = np.maximum(np.arange(1, len(v) + 1) - window, 0)
    cnt = n[1:] - n[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, (c[1:] - c[lo]) / cnt, np.nan)


def plot_learning_curves(csv_path, png_path, min_episodes: int = 10) -> str:
    """Plot return, success (+ validation, curriculum level), episode length, losses, KL/lr, entropy.

    csv_path: a trainer ``progress.csv``; a ``validation.csv`` beside it adds the
    validation success as markers (for soccer: the win rate against the scripted bot), and a
    self-play run's win rate against its opponent pool is drawn beside the training success. Episode statistics are drawn once the
    window holds ``min_episodes`` ended episodes (the first rows average one
    or two episodes), raw (thin) with a trailing mean over ~2 % of the run on
    top; dashed vertical lines mark resumes from a checkpoint. The x axis is
    millions of agent-steps. png_path: output file (written atomically).
    Returns png_path.
    """
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    rows = read_csv(csv_path)
    if not rows:
        raise ValueError(f"{csv_path} has no rows to plot")
    col = {k: np.array([r.get(k, np.nan) for r in rows], float) for k in rows[0]}
    x = col["agent_steps"] / 1e6
    early = col["episodes"] < min_episodes
    window = max(1, len(rows) // 50)
    fig, axes = plt.subplots(2, 3, figsize=(15, 8))

    def episodic(ax, k, title, color="C0", label=None):
        y = np.where(early, np.nan, col[k])
        ax.plot(x, y, color=color, alpha=0.3, lw=0.8)
        ax.plot(x, smooth(y, window), color=color, lw=1.8, label=label)
        ax.set_title(title)
    episodic(axes[0, 0], "return_mean", "team return (window mean)", label="return (undiscounted)")
    unshaped = col.get("return_unshaped_mean", np.full(len(x), np.nan))
    if np.any(np.isfinite(unshaped) & (np.abs(unshaped - col["return_mean"]) > 1e-12)):
        # potential-based shaping telescopes only under discounting: undiscounted it pays distance, so show both
        episodic(axes[0, 0], "return_unshaped_mean", "team return (window mean)", color="C1",
                 label="without the potential-based shaping")
        axes[0, 0].legend(fontsize=8)
    ax = axes[0, 1]
    episodic(ax, "success_rate", "success rate", label="training (window)")
    if np.isfinite(col.get("goal_fraction_mean", np.full(len(x), np.nan))).any():
        episodic(ax, "goal_fraction_mean", "success rate", color="C2", label="goals reached (window)")
    if np.isfinite(col.get("pool_win_rate", np.full(len(x), np.nan))).any():       # self-play (rl/selfplay.py)
        ax.plot(x, col["pool_win_rate"], color="C1", lw=1.2, label="win rate vs the pool (window)")
        for k, c, what in (("mix_bot_win_rate", "C6", "weakened bots"), ("mix_still_win_rate", "C7", "still robots")):
            if np.isfinite(col.get(k, np.full(len(x), np.nan))).any():     # the scripted-opponent mix
                ax.plot(x, col[k], color=c, lw=1.0, ls="--", label=f"win rate vs {what} (mix, window)")
    val = os.path.join(os.path.dirname(os.path.abspath(csv_path)), "validation.csv")
    if os.path.isfile(val):
        vrows = read_csv(val)
        if vrows and "success_rate" in vrows[0]:
            vs_bot = "win_rate_bot" in vrows[0]      # soccer's validation: matches against the full-strength bot
            ax.plot([r["agent_steps"] / 1e6 for r in vrows], [r["success_rate"] for r in vrows], "o-",
                    color="C3", ms=4, lw=1,
                    label="validation: win rate vs full-strength bot (Beta mean)" if vs_bot else "validation (Beta mean)")
            # further validation columns, drawn where a row has them
            for key, fmt, color, label in (
                    ("success_rate_sampled", "s--", "C4", "validation (sampled)"),
                    # soccer: 3 v 3 against still robots
                    ("win_rate_still", "v-.", "C8", "validation: win rate vs still robots, 3 v 3 (Beta mean)"),
                    # navigation: the demo's setting (3 robots, 5 goals, open terrain)
                    ("demo_success_rate", "^-.", "C5", "validation, demo setting (Beta mean)")):
                pts = [r for r in vrows if np.isfinite(r.get(key, np.nan))]
                if pts:
                    ax.plot([r["agent_steps"] / 1e6 for r in pts], [r[key] for r in pts], fmt,
                            color=color, ms=3, lw=1, label=label)
    ax.set_ylim(-0.02, 1.02)
    if np.isfinite(col.get("level_mean", np.full(len(x), np.nan))).any():
        lv = ax.twinx()
        lv.plot(x, np.where(early, np.nan, col["level_mean"]), color="0.5", lw=1, ls=":", label="level")
        lv.set_ylabel("curriculum level (dotted)")
    ax.legend(loc="best", fontsize=7, framealpha=0.85)
    episodic(axes[0, 2], "episode_length_mean", "episode length (decisions)")
    ax = axes[1, 0]
    ax.plot(x, col["surrogate_loss"], label="surrogate")
    ax.plot(x, col["value_loss"], label="value")
    ax.set_yscale("symlog", linthresh=1e-3)
    ax.legend(fontsize=8)
    ax.set_title("losses")
    ax = axes[1, 1]
    ax.semilogy(x, col["kl"], label="KL(old||new)", lw=0.8)
    ax.semilogy(x, col["learning_rate"], label="learning rate", lw=0.8)
    ax.legend(fontsize=8)
    ax.set_title("KL and learning rate")
    ax = axes[1, 2]
    ax.plot(x, col["entropy"], label="entropy (nats)")
    ax.plot(x, col["explained_variance"], label="explained variance")
    ax.legend(fontsize=8)
    ax.set_title("entropy, explained variance")
    resumes = x[col["resumed"] == 1] if "resumed" in col else []
    for ax in axes.flat:
        for r in resumes:
            ax.axvline(r, color="k", ls="--", lw=0.7, alpha=0.5)
        ax.set_xlabel("agent-steps (millions)" + ("; dashed: resumed" if len(resumes) else ""))
        ax.grid(alpha=0.3)
        ax.locator_params(axis="x", nbins=6)
    fig.tight_layout()
    return save_figure(fig, png_path, dpi=90)


def save_figure(fig, png_path, dpi=100) -> str:
    """Write a matplotlib figure to ``png_path`` atomically (temp file + os.replace) and close it."""
    import matplotlib.pyplot as plt
    try:
        with atomic_path(png_path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)
    return os.fspath(png_path)
