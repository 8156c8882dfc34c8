"""The training figures docs/soccer.md quotes for the self-play probes, read from the runs' progress.csv.

    python reports/soccer/probes/summary.py > reports/soccer/probes/summary.txt

Per run: the iteration of its first training win, the iterations at which a snapshot joined the pool,
the highest win rate against the pool (from 50 iterations after the start or
the last join on, when its window holds enough matches), and every 200 iterations the win rates of the mix's windows
(against the mixed-in bot, weakened or not, and against still robots; ``mix_*`` columns, over the last 200 such matches)
with the policy's entropy (nats).
Runs against a fixed opponent (``--opponent bot``): their training win rate and entropy every 200 iterations,
the win rate at iteration 30, its highest from there on, its lowest from iteration 100 on, and its mean over the
last 100 iterations.
A ``*_stopped`` run's label ends with the iteration it was stopped at (its last row).
With the bot curriculum, the iterations at which it raised the strength; each run's validation against
the full-strength bot. The previously shipped unaware run (reports/soccer/previous_selfplay/unaware) is printed beside them.
"""

import csv
import math
import pathlib

HERE = pathlib.Path(__file__).resolve().parent
RUNS = {"mix_aware_s0": HERE / "mix_aware_s0", "mix_unaware_s0": HERE / "mix_unaware_s0",
        "cur_aware_s0 (bot curriculum)": HERE / "cur_aware_s0",
        "cur_unaware_s0 (bot curriculum)": HERE / "cur_unaware_s0",
        "bot1_s0 (bots up to full strength)": HERE / "bot1_s0_stopped",
        "ft_aware_s0 (from the still-only run's iteration 600)": HERE / "ft_aware_s0",
        "ft_aware_s1 (from the still-only run's iteration 600)": HERE / "ft_aware_s1",
        "ft4k_aware_s0 (ft_aware_s0 with a 4,000-iteration schedule)": HERE / "ft4k_aware_s0_stopped",
        "ft_unaware_s0 (from the still-only run's iteration 600)": HERE / "ft_unaware_s0",
        "ft_unaware_s1 (from the still-only run's iteration 600)": HERE / "ft_unaware_s1",
        "ft_unaware_s0_from_mix_still (from the --mix-still run's iteration 600)":
            HERE / "ft_unaware_s0_from_mix_still",
        "botmix_aware_s0 (still robots, then the bot 80 % / still 20 %)":
            HERE / "botmix_aware_s0_stopped",
        "botmix_aware_s1 (likewise)": HERE / "botmix_aware_s1_stopped",
        "botmix_aware_s2 (likewise)": HERE / "botmix_aware_s2_stopped",
        "botmix_unaware_s0 (likewise)": HERE / "botmix_unaware_s0_stopped",
        "ent0_aware_s0 (botmix with --entropy-coef 0)": HERE / "ent0_aware_s0_stopped",
        "ent0_aware_s1 (botmix with --entropy-coef 0)": HERE / "ent0_aware_s1_stopped",
        "ent0_unaware_s0 (botmix with --entropy-coef 0)": HERE / "ent0_unaware_s0_stopped",
        "bot_ft_s0 (still robots, then the bot alone)": HERE / "bot_ft_s0",
        "bot_ft_s1 (still robots, then the bot alone)": HERE / "bot_ft_s1",
        "bot_ft_s2 (still robots, then the bot alone)": HERE / "bot_ft_s2",
        "ent0_bot_ft_s0 (bot_ft_s0 with --entropy-coef 0)": HERE / "ent0_bot_ft_s0",
        "ent0_bot_ft_s1 (bot_ft_s1 with --entropy-coef 0)": HERE / "ent0_bot_ft_s1",
        "bot3v3_s0 (still robots, then the bot alone, every match 3 v 3)": HERE / "bot3v3_s0",
        "bot3v3_s1 (likewise)": HERE / "bot3v3_s1",
        "bot3v3_s2 (likewise)": HERE / "bot3v3_s2",
        "bot3v3x2_s0 (bot3v3_s0, then the same stage again)": HERE / "bot3v3x2_s0",
        "bot3v3x2_s1 (likewise)": HERE / "bot3v3x2_s1",
        "bot3v3x2_s2 (likewise)": HERE / "bot3v3x2_s2",
        "bot3v3_unaware_s0 (the unaware still-only run, then the bot alone, 3 v 3)": HERE / "bot3v3_unaware_s0",
        "bot3v3_unaware_s1 (likewise)": HERE / "bot3v3_unaware_s1",
        "bf3v3_s0 (bot3v3_s0 with --ball-features)": HERE / "bf3v3_s0",
        "bf3v3_s1 (likewise)": HERE / "bf3v3_s1",
        "bf3v3_s2 (likewise)": HERE / "bf3v3_s2",
        "g995_3v3_s0 (bot3v3_s0 with --gamma 0.995)": HERE / "g995_3v3_s0",
        "g995_3v3_s1 (likewise)": HERE / "g995_3v3_s1",
        "g995_3v3_s2 (likewise)": HERE / "g995_3v3_s2",
        "e64_3v3_s0 (bot3v3_s0 with --envs 64 --iterations 500)": HERE / "e64_3v3_s0",
        "e64_3v3_s1 (likewise)": HERE / "e64_3v3_s1",
        "e64_3v3_s2 (likewise)": HERE / "e64_3v3_s2",
        "e64_3v3_unaware_s1 (bot3v3_unaware_s1's start and command with --envs 64 --iterations 500)":
            HERE / "e64_3v3_unaware_s1",
        "e64_3v3_unaware_s0 (likewise, from previous_still_only/soccer_unaware.npz)": HERE / "e64_3v3_unaware_s0",
        "e64_3v3_unaware_s2 (likewise, from still_only_unaware_s2)": HERE / "e64_3v3_unaware_s2",
        "e64b_3v3_s0 (e64_3v3_s0's command again, from its final policy)": HERE / "e64b_3v3_s0",
        "e64b_3v3_s1 (likewise)": HERE / "e64b_3v3_s1",
        "e64b_3v3_s2 (likewise)": HERE / "e64b_3v3_s2",
        "e64b_3v3_unaware_s0 (e64_3v3_unaware_s0's command again, from its final policy)": HERE / "e64b_3v3_unaware_s0",
        "e64b_3v3_unaware_s1 (likewise)": HERE / "e64b_3v3_unaware_s1",
        "e64b_3v3_unaware_s2 (likewise)": HERE / "e64b_3v3_unaware_s2",
        "e64b_mix_3v3_s2 (e64b_3v3_s2's command and start with --opponent self-play --mix-bot 0.8 --mix-still 0.2)":
            HERE / "e64b_mix_3v3_s2",
        "previous shipped unaware (self-play)": HERE.parent / "previous_selfplay" / "unaware"}


def num(x):
    return float(x) if x not in ("", None) else math.nan


def print_validation(folder):
    val = folder / "validation.csv"
    if val.is_file():
        vrows = list(csv.DictReader(open(val)))
        print("  validation vs the full-strength bot (20 matches each), win %: " + ", ".join(
            f"{r['iteration']}: {100 * num(r['win_rate_bot']):.0f}" for r in vrows))


for name, folder in RUNS.items():
    rows = list(csv.DictReader(open(folder / "progress.csv")))
    if folder.name.endswith("_stopped"):     # the iteration it was stopped at: its last row
        name = f"{name[:-1]}, stopped at {int(rows[-1]['iteration']):,})"
    if "snapshot_joined" not in rows[0]:   # a fixed opponent (--opponent bot / still): no pool, no mix
        print(f"{name}: training win rate (last 100 episodes, sampled actions, the run's team sizes) and policy entropy (nats) every "
              "200 iterations: " + ", ".join(
                  f"{r['iteration']}: {num(r['success_rate']):.0%} {num(r['entropy']):.2f}" for r in rows[199::200]))
        # the window holds 100 episodes; at about 3 episodes per iteration it first fills near iteration 30
        late = [(num(r["success_rate"]), r["iteration"]) for r in rows[99:] if not math.isnan(num(r["success_rate"]))]
        low = min(late) if late else (math.nan, "-")
        later = [num(r["success_rate"]) for r in rows[29:] if not math.isnan(num(r["success_rate"]))]
        high = max(later) if later else math.nan
        tail = [num(r["success_rate"]) for r in rows[-100:] if not math.isnan(num(r["success_rate"]))]
        print(f"  training win rate at iteration 30: {num(rows[29]['success_rate']):.0%}; highest from there on: "
              f"{high:.0%}; lowest from iteration 100 "
              f"on: {low[0]:.0%} (iteration {low[1]}); mean over the last 100 iterations: {sum(tail) / len(tail):.0%}")
        print_validation(folder)
        continue
    first = next((r["iteration"] for r in rows if num(r["success_rate"]) > 0), "never")
    joined = [r["iteration"] for r in rows if r["snapshot_joined"] == "1"]
    # the pool's window starts empty when a snapshot joins: skip the 50 iterations after each join
    last, settled = 0, []
    for r in rows:
        if r["snapshot_joined"] == "1":
            last = int(r["iteration"])
        if int(r["iteration"]) - last >= 50 and not math.isnan(num(r["pool_win_rate"])):
            settled.append(num(r["pool_win_rate"]))
    best = f"{max(settled):.1%}" if settled else "- (the pool never played: the mix takes every match)"
    print(f"{name}: first training win at iteration {first}; snapshots joined at {joined or 'none'}; "
          f"highest win rate against the pool {best}")
    if "mix_bot_win_rate" in rows[0]:
        for r in rows[199::200]:
            top = (f" (bot strength up to {num(r['mix_bot_strength_max']):.3g})"
                   if r.get("mix_bot_strength_max") not in (None, "") else "")
            print(f"  iteration {r['iteration']:>4}: vs the mix's bot win {num(r['mix_bot_win_rate']):.0%} "
                  f"loss {num(r['mix_bot_loss_rate']):.0%}{top}; vs still robots win "
                  f"{num(r['mix_still_win_rate']):.0%}; policy entropy {num(r['entropy']):.2f} nats")
        raised = [(r["iteration"], r["mix_bot_strength_max"]) for prev, r in zip(rows, rows[1:])
                  if r.get("mix_bot_strength_max") not in (None, "")
                  and r["mix_bot_strength_max"] != prev["mix_bot_strength_max"]]
        if raised:
            print("  the bot curriculum raised the strength at (iteration, new top): " + ", ".join(
                f"({i}, {num(v):.3g})" for i, v in raised))
    print_validation(folder)
