"""Learning curves of a training run (``progress.csv`` -> PNG)."""

from __future__ import annotations

import os

from gee.checkpoint import atomic_path

from .run import read_csv


def plot_learning_curves(csv_path, png_path) -> str:
    """Plot return, success, episode length, losses, KL/lr, entropy/explained variance.

    csv_path: a trainer ``progress.csv``; png_path: output file (written atomically). Returns png_path.
    """
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    rows = read_csv(csv_path)
    if not rows:
        raise ValueError(f"{csv_path} has no rows to plot")
    col = {k: [r[k] for r in rows] for k in rows[0]}
    x = col["agent_steps"]
    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    panels = [("return_mean", "team return (window mean)"), ("success_rate", "success rate"),
              ("episode_length_mean", "episode length (decisions)")]
    for ax, (k, title) in zip(axes[0], panels):
        ax.plot(x, col[k])
        ax.set_title(title)
    ax = axes[1, 0]
    ax.plot(x, col["surrogate_loss"], label="surrogate")
    ax.plot(x, col["value_loss"], label="value")
    ax.set_yscale("symlog", linthresh=1e-3)
    ax.legend()
    ax.set_title("losses")
    ax = axes[1, 1]
    ax.semilogy(x, col["kl"], label="KL(old||new)")
    ax.semilogy(x, col["learning_rate"], label="learning rate")
    ax.legend()
    ax.set_title("KL and learning rate")
    ax = axes[1, 2]
    ax.plot(x, col["entropy"], label="entropy (nats)")
    ax.plot(x, col["explained_variance"], label="explained variance")
    ax.legend()
    ax.set_title("entropy, explained variance")
    for ax in axes.flat:
        ax.set_xlabel("agent steps")
        ax.grid(alpha=0.3)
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
