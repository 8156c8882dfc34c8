"""Behaviour cloning of the scripted bot into a soccer policy (DAgger), a start for PPO.

    OPENBLAS_NUM_THREADS=1 python reports/soccer/probes/bc_bot.py --out DIR [--unaware] [--ball-features] [--rounds 4]

Why: the bot (``sim/soccer_bot.py``: get behind the ball, push it at the goal, a keeper, holders)
beats still robots in every match, but PPO from scratch finds that skill slowly (the shipped aware
policy: 51.8 % against still robots). A policy that starts as a copy of the bot can spend its PPO
iterations on beating it. The student is a network of the soccer runs' architecture (the one
``multientity train soccer`` builds, float32; ``--unaware`` for the neighbour-unaware variant, whose
teammate and opponent categories stay empty, so it cannot see what the bot sees; ``--ball-features``
for rows that also hold the ball relative to each robot, ``sim/soccer.py``), trained by
supervised learning to output the bot's command as its Beta mean (squared error in the unit box; the
labels clipped to [0.02, 0.98] so that a bound is not asked of a mean that only reaches it at
infinite parameters). DAgger (Ross, Gordon & Bagnell 2011): round 0's matches are played by the bot;
in every later round the student plays, the bot labels every observation the student visits, and the
student is retrained on everything gathered so far. The gradient is carried by hand through the Beta
mean ``mu = alpha / (alpha + beta)``: ``dmu/dalpha = beta / (alpha + beta)^2``,
``dmu/dbeta = -alpha / (alpha + beta)^2``.

Matches for data: 1-3 robots against 0-3 opponents (the training ranges), opponents the bot at a
strength drawn from U(0, 1) (80 %) or still robots (20 %), seeds 30000 + ... (disjoint from the
evaluation's). After every round the student plays 3 v 3 against still robots and against the
full-strength bot (``--eval-matches`` each, seeds 7000 + k, Beta mean), as ``multientity reproduce
soccer`` plays them. Output: ``DIR/bc_bot.csv``, ``DIR/bc_bot.md`` (written by the script) and
``DIR/bc_bot.npz``, a checkpoint that ``load_policy`` and ``multientity train soccer --init-policy``
read (its value head untrained).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import pathlib
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from gee.optim import Adam  # noqa: E402
from multientity import cli  # noqa: E402
from multientity.cmd_reproduce_soccer import play, tally  # noqa: E402
from rl import beta, load_policy  # noqa: E402
from rl.policy import save_checkpoint  # noqa: E402
from sim.soccer_bot import SoccerBot  # noqa: E402

CATEGORIES = ("teammates", "opponents")


def template(unaware, seed, ball_features=False):
    """A policy of the soccer runs' architecture, from a one-iteration ``multientity train soccer`` run
    (so that its spec, categories and observation layout are the trainer's own)."""
    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(io.StringIO()):
        argv = ["train", "soccer", "--iterations", "1", "--envs", "2", "--steps-per-env", "8",
                "--num-mini-batches", "1", "--num-learning-epochs", "1", "--seed", str(seed), "--out", tmp]
        if cli.main(argv + (["--unaware"] if unaware else []) + (["--ball-features"] if ball_features else [])) != 0:
            raise RuntimeError("the template run failed")
        return load_policy(pathlib.Path(tmp) / "policy.npz")


def beta_mean(ac, obs):
    out = ac.forward(obs, with_value=False)
    a, b = out["alpha"].astype(np.float64), out["beta"].astype(np.float64)
    return a, b, beta.mean(a, b)


def gather(student, driver_is_bot, matches, seed, unaware, ball_features=False):
    """Rows (obs, label) of ``matches`` single matches: every learning-team robot's observation and the
    bot's command for it in the unit box (A, 3)."""
    env = sim.make("soccer", n_robots=(1, 3), n_opponents=(0, 3), seed=seed, record=False,
                   observe_teammates=not unaware, observe_opponents=not unaware, ball_features=ball_features)
    rng = np.random.default_rng(seed)
    low, high = student.action_low, student.action_high
    rows = []
    for m in range(matches):
        if rng.uniform() < 0.8:
            env.set_opponent("bot", bot_strength=float(rng.uniform()))
        else:
            env.set_opponent("still")
        obs = env.reset(seed + m)
        expert = SoccerBot()
        expert.reset(seed + 100000 + m)
        while not env.done:
            u = expert(env.world_state())
            label = np.clip((u - low) / (high - low), 0.02, 0.98)
            rows.append(({k: np.array(v) for k, v in obs.items()}, label))
            a = u if driver_is_bot else student.act(obs, deterministic=True)
            obs, _, _, _, _ = env.step(a)
    return rows


def stack(rows):
    """Rows with differing entity counts -> one dataset padded to the largest count per category."""
    data = {"local": np.concatenate([o["local"] for o, _ in rows]).astype(np.float32)}
    for c in CATEGORIES:
        k_max = max(o[c].shape[1] for o, _ in rows)
        d = rows[0][0][c].shape[2]
        xs, ms = [], []
        for o, _ in rows:
            x, mk = o[c], o[c + "_mask"]
            pad = k_max - x.shape[1]
            xs.append(np.pad(x.reshape(len(x), -1, d), ((0, 0), (0, pad), (0, 0))))
            ms.append(np.pad(mk.reshape(len(mk), -1), ((0, 0), (0, pad))))
        data[c], data[c + "_mask"] = np.concatenate(xs).astype(np.float32), np.concatenate(ms).astype(bool)
    return data, np.concatenate([y for _, y in rows])


def take(data, idx):
    return {k: v[idx] for k, v in data.items()}


def mse(student, data, y, batch=4096):
    err = sum(float(((beta_mean(student.ac, take(data, np.arange(i, min(i + batch, len(y)))))[2]
                      - y[i:i + batch]) ** 2).sum()) for i in range(0, len(y), batch))
    return err / y.size


def fit(student, opt, data, y, epochs, batch, rng):
    """Minibatch Adam on L = mean over samples and action dims of (mu - mu_bot)^2."""
    n = len(y)
    for _ in range(epochs):
        order = rng.permutation(n)
        for i in range(0, n, batch):
            idx = order[i:i + batch]
            a, b, mu = beta_mean(student.ac, take(data, idx))
            dmu = 2.0 * (mu - y[idx]) / mu.size                      # dL/dmu
            s2 = (a + b) ** 2
            student.ac.zero_grad()
            student.ac.backward({"alpha": dmu * b / s2, "beta": -dmu * a / s2}, input_grads=False)
            opt.step(student.ac.grads)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--unaware", action="store_true", help="the neighbour-unaware variant")
    ap.add_argument("--ball-features", action="store_true",
                    help="rows that also hold the ball relative to each robot (not in the paper)")
    ap.add_argument("--rounds", type=int, default=4, help="DAgger rounds after the bot's round 0")
    ap.add_argument("--matches", type=int, default=48, help="matches gathered per round")
    ap.add_argument("--epochs", type=int, default=10, help="passes over the aggregated data per round")
    ap.add_argument("--batch", type=int, default=512)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--eval-matches", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    student = template(args.unaware, args.seed, args.ball_features)
    flags = (not args.unaware, not args.unaware)
    opt = Adam(student.ac.params, lr=args.lr)
    rng = np.random.default_rng(args.seed)
    rows, table, t0 = [], [], time.perf_counter()
    for r in range(args.rounds + 1):
        new = gather(student, r == 0, args.matches, 30000 + 1000 * r, args.unaware, args.ball_features)
        held = new[::10]                                  # this round's held-out tenth
        rows += [x for i, x in enumerate(new) if i % 10]
        data, y = stack(rows)
        fit(student, opt, data, y, args.epochs, args.batch, rng)
        hd, hy = stack(held)
        res = {o: tally(play((student, flags), o, args.eval_matches, 7000)) for o in ("still", "bot")}
        row = {"round": r, "driver": "bot" if r == 0 else "student", "samples": len(y),
               "train_mse": mse(student, data, y), "held_out_mse": mse(student, hd, hy)}
        for o, t in res.items():
            row.update({f"{o}_win": t["win_rate"], f"{o}_lo": t["win_ci95"][0], f"{o}_hi": t["win_ci95"][1],
                        f"{o}_loss": t["loss"] / t["matches"]})
        row["minutes"] = (time.perf_counter() - t0) / 60
        table.append(row)
        print(f"round {r} ({row['driver']:7s} plays): {len(y):7,d} samples, mse train {row['train_mse']:.5f} "
              f"held-out {row['held_out_mse']:.5f}; 3v3 wins: still {row['still_win']:.1%} "
              f"[{row['still_lo']:.1%}, {row['still_hi']:.1%}], bot {row['bot_win']:.1%} "
              f"[{row['bot_lo']:.1%}, {row['bot_hi']:.1%}] (losses {row['bot_loss']:.1%}); "
              f"{row['minutes']:.1f} min", flush=True)
        with open(out / "bc_bot.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(table[0]))
            w.writeheader()
            w.writerows(table)
        spec = dict(student.spec, extra=dict(student.spec["extra"], behaviour_cloned={
            "expert": "sim.soccer_bot.SoccerBot()", "script": "reports/soccer/probes/bc_bot.py",
            "rounds": r, "matches": args.matches, "epochs": args.epochs, "seed": args.seed}))
        for k in ("iteration", "agent_steps", "env_steps", "elapsed_s", "kind", "rl_format_version", "format",
                  "versions"):
            spec.pop(k, None)
        save_checkpoint(out / "bc_bot.npz", student.ac.params, spec)
    name = ("unaware" if args.unaware else "aware") + (" (with ball features)" if args.ball_features else "")
    lines = [f"Behaviour cloning of the scripted bot into the {name} soccer network (`bc_bot.py`, DAgger; "
             "written by the script). 3 v 3 evaluation, Beta mean, "
             f"{args.eval_matches} matches per opponent (seeds 7000 + k).", "",
             "| round | plays | samples | MSE train | MSE held-out | wins vs still (95 %) | wins vs bot (95 %) | "
             "losses vs bot |", "|---|---|---|---|---|---|---|---|"]
    for r in table:
        lines.append(f"| {r['round']} | {r['driver']} | {r['samples']:,} | {r['train_mse']:.5f} | "
                     f"{r['held_out_mse']:.5f} | {r['still_win']:.1%} [{r['still_lo']:.1%}, {r['still_hi']:.1%}] | "
                     f"{r['bot_win']:.1%} [{r['bot_lo']:.1%}, {r['bot_hi']:.1%}] | {r['bot_loss']:.1%} |")
    (out / "bc_bot.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
