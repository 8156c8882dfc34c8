"""The packing grid (robots x boxes) as numbers, heat maps and the paper's claims checked one by one.

``grid`` throughout: ``{(n_robots, n_boxes): summary}`` with the summary of :func:`summarize_cell`.
Trends over robot counts are Kendall's tau (``scipy.stats.kendalltau``, two-sided p-value): a
claim "more robots -> higher success" *holds* for a box count when tau > 0 with p < 0.05, is a
*not significant* when tau > 0 with p >= 0.05, and *does not hold* when tau <= 0 (or
when success is the same at every robot count). Completion times are the mean over the successful
episodes of a cell, used only where a cell has at least :data:`MIN_TIMES` of them.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import kendalltau

from multientity.evaluation import wilson_interval

MIN_TIMES = 3             # successful episodes a cell needs before its mean completion time is used
P_LEVEL = 0.05


def summarize_cell(results: list[dict]) -> dict:
    """Episodes, successes, rate with its Wilson 95 % interval, completion time (mean, std, median over
    successful episodes, s), mean fraction of boxes in the site at the end."""
    n, wins = len(results), sum(r["success"] for r in results)
    times = [r["completion_time_s"] for r in results if r["success"]]
    return {"episodes": n, "successes": wins, "success_rate": wins / n, "success_ci95": list(wilson_interval(wins, n)),
            "time_mean_s": float(np.mean(times)) if times else None,
            "time_std_s": float(np.std(times)) if times else None,
            "time_median_s": float(np.median(times)) if times else None, "n_times": len(times),
            "boxes_in_site_fraction": float(np.mean([r["boxes_in_site"] / r["n_boxes"] for r in results]))}


def _time(s):
    return s["time_mean_s"] if s["n_times"] >= MIN_TIMES else None


def trend(xs, ys) -> dict:
    """Kendall's tau of ys over xs (pairs with ys None dropped): tau, p, n (tau None if undefined)."""
    pairs = [(x, y) for x, y in zip(xs, ys) if y is not None]
    if len(pairs) < 3 or len({y for _, y in pairs}) < 2:
        return {"tau": None, "p": None, "n": len(pairs)}
    res = kendalltau(*zip(*pairs))
    return {"tau": float(res.statistic), "p": float(res.pvalue), "n": len(pairs)}


def verdict(t: dict, sign: int) -> str:
    """'holds' / 'not significant' / 'does not hold' / 'no variation' / 'too few cells' for a trend
    expected to have ``sign``."""
    if t["tau"] is None:
        return "no variation" if t["n"] >= 3 else "too few cells"
    if sign * t["tau"] > 0:
        return "holds" if t["p"] < P_LEVEL else "not significant"
    return "does not hold"


def elasticity(points):
    """``(slope, R_min, R_max)`` of the least-squares line of log(time) on log(robots) through
    ``points`` [(robots, time s)], or None with fewer than two robot counts: -1 means twice the
    robots take half the time, 0 that robots do not matter."""
    if len(points) < 2:
        return None
    r, t = np.log([p[0] for p in points]), np.log([p[1] for p in points])
    return float(np.polyfit(r, t, 1)[0]), points[0][0], points[-1][0]


def _trend_text(t):
    return "—" if t["tau"] is None else f"τ = {t['tau']:+.2f}, p = {t['p']:.3f}"


def _trend_cell(t, sign):
    v = verdict(t, sign)
    return v if t["tau"] is None else f"{v} ({_trend_text(t)})"


def _pct(x):
    return f"{100 * x:.0f} %"


def claims(grid: dict, trained_max_robots: int | None = None) -> list[str]:
    """Markdown: the paper's qualitative claims about the grid, one by one, each with its numbers;
    with ``trained_max_robots``, claim 1 also inside and beyond the robot counts trained on."""
    robots = sorted({r for r, _ in grid})
    boxes = sorted({b for _, b in grid})
    L = ["", "## The paper's claims, checked one by one", "",
         "Trend tests are Kendall's τ over the robot counts of one box count: *holds* = τ in the claimed "
         f"direction with p < {P_LEVEL}, *not significant* = the claimed direction with p ≥ "
         f"{P_LEVEL}, *does not hold* = no trend or the opposite one. Completion times count only cells with "
         f"≥ {MIN_TIMES} successful episodes.", ""]
    if len(robots) < 2:
        return L + ["The grid has a single robot count: no claim about more robots can be checked."]
    rows, success_t, time_t, gains, speedups = [], {}, {}, {}, {}
    for b in boxes:
        cells = [grid[(r, b)] for r in robots]
        success_t[b] = trend(robots, [s["success_rate"] for s in cells])
        time_t[b] = trend(robots, [_time(s) for s in cells])
        gains[b] = (cells[-1]["success_rate"] - cells[0]["success_rate"], gain_variance(cells[0], cells[-1]))
        speedups[b] = elasticity([(r, _time(s)) for r, s in zip(robots, cells) if _time(s) is not None])
        lo0, hi0 = cells[0]["success_ci95"]
        lo1, hi1 = cells[-1]["success_ci95"]
        rows.append(f"| {b} | {_pct(cells[0]['success_rate'])} [{_pct(lo0)}, {_pct(hi0)}] | "
                    f"{_pct(cells[-1]['success_rate'])} [{_pct(lo1)}, {_pct(hi1)}] | "
                    f"{_trend_cell(success_t[b], +1)} | {_trend_cell(time_t[b], -1)} | "
                    + (f"{speedups[b][0]:+.2f} ({speedups[b][1]}–{speedups[b][2]} robots)" if speedups[b] else "—")
                    + " |")
    L += [f"| boxes | success with {_n_robots(robots[0])} (95 % CI) | success with {robots[-1]} robots | "
          "more robots → higher success | more robots → less time | time elasticity d log t / d log R "
          "(robot counts with times) |", "|---|---|---|---|---|---|"] + rows
    n_succ = sum(verdict(success_t[b], +1) == "holds" for b in boxes)
    n_time = sum(verdict(time_t[b], -1) == "holds" for b in boxes)
    L += ["", f"1. **As the number of robots increases, the task is more likely to succeed**: holds (significant) "
          f"for {n_succ} of {len(boxes)} box counts"
          + (f" ({', '.join(str(b) for b in boxes if verdict(success_t[b], +1) == 'holds')})" if n_succ else "")
          + "; " + _others(boxes, success_t, +1, "episodes") + ".",
          f"2. **... and requires less time**: holds (significant) for {n_time} of {len(boxes)} box counts"
          + (f" ({', '.join(str(b) for b in boxes if verdict(time_t[b], -1) == 'holds')})" if n_time else "")
          + "; " + _others(boxes, time_t, -1, f"≥ {MIN_TIMES} successes") + "."]
    if trained_max_robots is not None:
        L.append("   - " + _inside_and_beyond(grid, robots, boxes, int(trained_max_robots)))
    L.append("3. **... especially for higher numbers of boxes**: " + _especially(boxes, gains, speedups, robots))
    L.append("4. **Completion time decreases with more robots even with one box**: " + _one_box(grid, robots, time_t))
    L.append("5. **This persists for every combination once robots outnumber boxes**: "
             + _persists(grid, robots, boxes))
    named = [b for b in (4, 6, 8) if b in boxes]
    if named:
        L.append("6. **More robots → higher success for 4, 6 and 8 boxes** (the issue's check): " + "; ".join(
            f"{b} boxes: {_trend_cell(success_t[b], +1)}, success "
            f"{' → '.join(_pct(grid[(r, b)]['success_rate']) for r in robots)} for {robots[0]}..{robots[-1]} robots"
            for b in named) + ".")
    return L


def sign_test(n_positive: int, n: int) -> float:
    """Two-sided binomial sign test: p of at least this lopsided a split of n signs under p = 1/2."""
    from scipy.stats import binomtest
    return float(binomtest(n_positive, n, 0.5).pvalue) if n else float("nan")


def _inside_and_beyond(grid, robots, boxes, trained):
    """Claim 1 split at the largest robot count trained on: per box count Kendall's tau over
    1..trained and over trained..max, and a sign test over the box counts of each side."""
    parts = []
    for name, rs in (("inside the training range", [r for r in robots if r <= trained]),
                     ("beyond it", [r for r in robots if r >= trained])):
        if len(rs) < 3:
            parts.append(f"{name} ({len(rs)} robot counts): cannot be checked")
            continue
        ts = {b: trend(rs, [grid[(r, b)]["success_rate"] for r in rs]) for b in boxes}
        varied = [b for b in boxes if ts[b]["tau"] is not None]
        up = [b for b in varied if ts[b]["tau"] > 0]
        down_sig = [b for b in varied if ts[b]["tau"] < 0 and ts[b]["p"] < P_LEVEL]
        p = sign_test(len(up), len(varied))
        parts.append(f"{name} ({rs[0]}–{rs[-1]} robots): success rises (τ > 0) for {len(up)} of the {len(varied)} "
                     f"box counts whose success varies (sign test p = {p:.3f})"
                     + (f", falls significantly for {_count_words(down_sig)}" if down_sig else ""))
    return (f"**Split at {trained} robots, the most the policy was trained with**: " + "; ".join(parts) + ".")


def _others(boxes, trends, sign, cells_with):
    parts = []
    for word, text in (("not significant", "the claimed direction but not significant for"),
                       ("does not hold", "does not hold for"),
                       ("no variation", "shows no trend (the same value at every robot count) for"),
                       ("too few cells", f"cannot be checked (fewer than 3 robot counts with {cells_with}) for")):
        bs = [b for b in boxes if verdict(trends[b], sign) == word]
        if bs:
            parts.append(f"{text} {_count_words(bs)}")
    return "; ".join(parts) if parts else "no exceptions"


def _n_robots(n):
    return f"{n} robot" + ("s" if n != 1 else "")


def _count_words(bs):
    """[1] -> '1 box', [2, 3] -> '2 and 3 boxes', [1, 2, 5] -> '1, 2 and 5 boxes'."""
    if len(bs) == 1:
        return f"{bs[0]} box" + ("es" if bs[0] != 1 else "")
    return ", ".join(str(b) for b in bs[:-1]) + f" and {bs[-1]} boxes"


def _span(bs):
    return f"{bs[0]} box{'es' if bs[0] > 1 else ''}" if len(bs) == 1 else f"{bs[0]}–{bs[-1]} boxes"


def gain_variance(a: dict, b: dict) -> float:
    """Variance of the difference of two cells' success rates (independent binomials), each rate
    estimated as (successes + 1) / (episodes + 2) so that a cell at 0 % or 100 % keeps a variance."""
    def var(c):
        p = (c["successes"] + 1) / (c["episodes"] + 2)
        return p * (1 - p) / c["episodes"]
    return var(a) + var(b)


def gain_test(gains: dict, few, many) -> dict:
    """Mean success gains of the box counts ``few`` and ``many`` (``gains[b] = (gain, variance)``), and
    z-scores of the many-box mean gain and of its difference from the few-box one (normal
    approximation; |z| > 1.96 is p < 0.05 two-sided)."""
    g_few, g_many = np.mean([gains[b][0] for b in few]), np.mean([gains[b][0] for b in many])
    v_few = sum(gains[b][1] for b in few) / len(few) ** 2
    v_many = sum(gains[b][1] for b in many) / len(many) ** 2
    return {"few": float(g_few), "many": float(g_many), "z_many": float(g_many / np.sqrt(v_many)),
            "z_diff": float((g_many - g_few) / np.sqrt(v_many + v_few))}


Z_LEVEL = 1.96            # |z| of p = 0.05, two-sided


def _especially(boxes, gains, speedups, robots):
    if len(boxes) < 2:
        return "needs at least two box counts."
    half = len(boxes) // 2
    few, many = boxes[:half], boxes[half:]
    t = gain_test(gains, few, many)
    g_few, g_many = t["few"], t["many"]
    s_few = [speedups[b][0] for b in few if speedups[b]]
    s_many = [speedups[b][0] for b in many if speedups[b]]
    if g_many > 0 and g_many > g_few:
        word = ("holds (both z > 1.96, p < 0.05)" if min(t["z_many"], t["z_diff"]) > Z_LEVEL
                else "goes the claimed way but is not significant (needs both z > 1.96, p < 0.05)")
    elif g_many <= 0:
        word = "does not hold (more robots do not raise success with many boxes)"
    else:
        word = "does not hold"
    text = (f"the success gain from {robots[0]} to {robots[-1]} robots averages {100 * g_many:+.0f} points for "
            f"{_span(many)} (z = {t['z_many']:+.2f} against no gain) against {100 * g_few:+.0f} points for "
            f"{_span(few)} (difference z = {t['z_diff']:+.2f}), so for success it {word}")
    if s_few and s_many:
        holds = np.mean(s_many) < min(np.mean(s_few), 0.0)
        text += (f"; the time elasticity d log t / d log R (−1: twice the robots, half the time) averages "
                 f"{np.mean(s_many):+.2f} for many boxes against {np.mean(s_few):+.2f} for few, so for time it "
                 f"{'holds' if holds else 'does not hold'}.")
    else:
        text += "; for time it cannot be checked (too few box counts with completion times at two robot counts)."
    return text


def _one_box(grid, robots, time_t):
    if 1 not in {b for _, b in grid}:
        return "the grid has no one-box row."
    cells = [(r, grid[(r, 1)]) for r in robots if _time(grid[(r, 1)]) is not None]
    if len(cells) < 2:
        return "cannot be checked (fewer than two robot counts with completion times)."
    (r0, a), (r1, z) = cells[0], cells[-1]
    return (f"{_trend_cell(time_t[1], -1)}; mean completion time "
            f"{a['time_mean_s']:.1f} ± {a['time_std_s']:.1f} s with {_n_robots(r0)}, {z['time_mean_s']:.1f} ± "
            f"{z['time_std_s']:.1f} s with {r1} robots; by robot count: "
            + ", ".join(f"{r}: {s['time_mean_s']:.1f}" for r, s in cells) + " s.")


def _persists(grid, robots, boxes):
    falls, steps, broken = 0, 0, []
    for b in boxes:
        rs = [r for r in robots if r > b and _time(grid[(r, b)]) is not None]
        for r0, r1 in zip(rs, rs[1:]):
            if r1 != r0 + 1:
                continue
            steps += 1
            if _time(grid[(r1, b)]) < _time(grid[(r0, b)]):
                falls += 1
            else:
                broken.append(f"{r0}→{r1} robots with {_count_words([b])}")
    if not steps:
        return "cannot be checked (no neighbouring robot counts above the box count with completion times)."
    return (f"of the {steps} steps from R to R + 1 robots with R > boxes (both cells with ≥ {MIN_TIMES} successes), "
            f"the mean completion time falls in {falls} ({100 * falls / steps:.0f} %), so it "
            + ("holds." if falls == steps else "does not hold for every combination; it rises or stays at "
               + ", ".join(broken[:12]) + (" ..." if len(broken) > 12 else "") + "."))


def tables(grid: dict) -> list[str]:
    """Markdown tables of the grid: success (successes / episodes) and mean completion time."""
    robots = sorted({r for r, _ in grid})
    boxes = sorted({b for _, b in grid})
    head = "| boxes \\ robots | " + " | ".join(str(r) for r in robots) + " |"
    sep = "|---|" + "---|" * len(robots)
    L = ["", "Success rate (successes / episodes):", "", head, sep]
    for b in boxes:
        L.append(f"| {b} | " + " | ".join(f"{_pct(grid[(r, b)]['success_rate'])} ({grid[(r, b)]['successes']}/"
                                           f"{grid[(r, b)]['episodes']})" for r in robots) + " |")
    L += ["", "Mean completion time of the successful episodes (s; — none):", "", head, sep]
    for b in boxes:
        L.append(f"| {b} | " + " | ".join("—" if grid[(r, b)]["time_mean_s"] is None
                                           else f"{grid[(r, b)]['time_mean_s']:.1f}" for r in robots) + " |")
    return L


def heatmaps(grid: dict, success_path, time_path, time_limit_s: float, episodes: int):
    """Two PNG heat maps (boxes down, robots across), each cell annotated: success rate (%) and mean
    completion time of the successful episodes (s, grey where none). Written atomically."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gee.checkpoint import atomic_path
    robots = sorted({r for r, _ in grid})
    boxes = sorted({b for _, b in grid})
    succ = np.array([[grid[(r, b)]["success_rate"] for r in robots] for b in boxes])
    time = np.array([[np.nan if grid[(r, b)]["time_mean_s"] is None else grid[(r, b)]["time_mean_s"]
                      for r in robots] for b in boxes])
    for path, values, title, cmap, vmax, fmt in (
            (success_path, 100 * succ, f"success rate (%) within {time_limit_s:g} s", "viridis", 100, "{:.0f}"),
            (time_path, time, f"mean completion time (s) of successful episodes, limit {time_limit_s:g} s",
             "magma_r", time_limit_s, "{:.1f}")):
        fig, ax = plt.subplots(figsize=(1.2 + 0.62 * len(robots), 1.0 + 0.55 * len(boxes)))
        cm = plt.get_cmap(cmap).copy()
        cm = cm.with_extremes(bad="0.8")
        im = ax.imshow(np.ma.masked_invalid(values), origin="lower", cmap=cm, vmin=0, vmax=vmax, aspect="auto")
        for i in range(len(boxes)):
            for j in range(len(robots)):
                v = values[i, j]
                text = "—" if not np.isfinite(v) else fmt.format(v)
                shade = im.norm(v) if np.isfinite(v) else 0.5
                dark = shade > 0.6 if cmap == "viridis" else shade < 0.4
                ax.text(j, i, text, ha="center", va="center", fontsize=7, color="k" if dark else "w")
        ax.set_xticks(range(len(robots)), [str(r) for r in robots])
        ax.set_yticks(range(len(boxes)), [str(b) for b in boxes])
        ax.set_xlabel("robots")
        ax.set_ylabel("boxes")
        ax.set_title(f"{title}\n{episodes} seeded episodes per cell", fontsize=9)
        fig.colorbar(im, ax=ax, fraction=0.05)
        fig.tight_layout()
        try:
            with atomic_path(path, suffix=".png") as tmp:
                fig.savefig(tmp, dpi=110)
        finally:
            plt.close(fig)
    return success_path, time_path
