"""Can a concatenation network *represent* the shipped GEE navigation policy? Behaviour cloning with DAgger.

    OPENBLAS_NUM_THREADS=1 python reports/navigation/learner/round7/bc_probe.py --out DIR [--rounds 4]

Concatenation never learns navigation with PPO here (0 % on the cross-corridor test, where the paper
has 86.4 %). This separates two explanations: the concatenation network cannot express (or cannot
generalise to) a good policy, or PPO cannot find one with it. A student network, concatenation or a
freshly initialised GEE (the control), is trained by supervised learning to output the shipped GEE
policy's action (the Beta mean, in the unit box [0, 1]^3) on the observations of the cross-corridor
test setting (4 robots, 3 goals). DAgger (Ross, Gordon & Bagnell 2011): round 0's data come from
episodes the expert drives; in every later round the student drives, the expert labels every
observation the student visits, and the student is retrained on everything gathered so far. No
reward, no PPO: only the function class and its fit to the expert are tested.

Per round it prints and writes (``DIR/bc_probe.csv``, ``DIR/bc_probe.md``): samples so far, the
training and held-out mean squared error of the action mean, and the student's success on the 100
cross-corridor test episodes (seeds 1000 + k, Beta mean, batched); each student's final network is
saved as ``DIR/bc_<encoder>.npz``, a checkpoint ``load_policy`` and ``multientity train --init-policy``
read (its value head untrained: the initialisation's). Training episodes use seeds
20000 + ..., disjoint from the test's. The students have the architecture of the PPO runs
(``gee.ActorCritic`` defaults, float32); the loss is backpropagated by hand through the Beta mean
``mu = alpha / (alpha + beta)``: ``dmu/dalpha = beta / (alpha + beta)^2``,
``dmu/dbeta = -alpha / (alpha + beta)^2``.
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[4]
sys.path.insert(0, str(ROOT))

import gee  # noqa: E402
from gee.optim import Adam  # noqa: E402
from multientity.evaluation import run_episodes_batched, summarize  # noqa: E402
from rl import Policy, beta, load_policy  # noqa: E402
from rl.policy import save_checkpoint  # noqa: E402

EXPERT = ROOT / "checkpoints" / "navigation_gee.npz"
CATEGORIES = ("neighbors", "goals")


def beta_mean(ac, obs):
    """Beta parameters and mean of ``ac`` on ``obs``: alpha, beta, mu, each (B, 3) float64, mu in the
    unit box (the action before scaling to the bounds). No value head."""
    out = ac.forward(obs, with_value=False)
    a, b = out["alpha"].astype(np.float64), out["beta"].astype(np.float64)
    return a, b, beta.mean(a, b)


class Recorder:
    """An agent for ``run_episodes_batched``: acts with ``driver`` (a Policy), stores every live agent's
    observation (``local (A, L)``, each category ``(A, K_c, d_c)`` and its mask ``(A, K_c)``) with the
    expert's Beta-mean action in the unit box ``(A, 3)`` as its label."""

    def __init__(self, driver, expert):
        self.driver, self.expert, self.rows = driver, expert, []

    def act(self, obs, deterministic=True):
        live = np.asarray(obs["agent_mask"], bool)
        label = beta_mean(self.expert.ac, self.expert.network_input(obs))[2]
        keep = {k: np.asarray(obs[k])[live] for k in ["local", *CATEGORIES, *(c + "_mask" for c in CATEGORIES)]}
        self.rows.append((keep, label[live]))
        return self.driver.act(obs, deterministic=True)


def make_student(encoder, expert, seed):
    """A fresh network of the PPO runs' architecture (float32) as a Policy in the expert's action bounds."""
    cfg = expert.ac.config
    ac = gee.ActorCritic(local_dim=cfg["local_dim"], entity_dims=cfg["entity_dims"], action_dim=cfg["action_dim"],
                         encoder=encoder, seed=seed, dtype=np.float32)
    return Policy(ac, expert.action_low, expert.action_high)


def stack(rows, k_max):
    """Rows of (obs, label) with differing entity counts -> one dataset padded to k_max entities."""
    data = {"local": np.concatenate([o["local"] for o, _ in rows])}
    for c in CATEGORIES:
        parts, masks = [], []
        for o, _ in rows:
            x, m = o[c], o[c + "_mask"]
            pad = k_max[c] - x.shape[1]
            parts.append(np.pad(x, ((0, 0), (0, pad), (0, 0))))
            masks.append(np.pad(m, ((0, 0), (0, pad))))
        data[c], data[c + "_mask"] = np.concatenate(parts), np.concatenate(masks)
    return data, np.concatenate([y for _, y in rows])


def take(data, idx):
    return {k: v[idx] for k, v in data.items()}


def mse(student, data, y, batch=4096):
    err = [((beta_mean(student.ac, take(data, np.arange(i, min(i + batch, len(y)))))[2] - y[i:i + batch]) ** 2).sum()
           for i in range(0, len(y), batch)]
    return float(np.sum(err) / y.size)


def fit(student, opt, data, y, epochs, batch, rng):
    """Minibatch Adam on L = mean over samples and action dims of (mu - mu_expert)^2."""
    n = len(y)
    for _ in range(epochs):
        order = rng.permutation(n)
        for i in range(0, n, batch):
            idx = order[i:i + batch]
            obs = take(data, idx)
            a, b, mu = beta_mean(student.ac, obs)
            dmu = 2.0 * (mu - y[idx]) / mu.size                      # dL/dmu
            s2 = (a + b) ** 2
            student.ac.zero_grad()
            student.ac.backward({"alpha": dmu * b / s2, "beta": -dmu * a / s2}, input_grads=False)
            opt.step(student.ac.grads)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--encoders", nargs="+", default=["concat", "gee"])
    ap.add_argument("--rounds", type=int, default=4, help="DAgger rounds after the expert's round 0")
    ap.add_argument("--episodes", type=int, default=32, help="training episodes gathered per round")
    ap.add_argument("--epochs", type=int, default=15, help="passes over the aggregated data per round")
    ap.add_argument("--batch", type=int, default=512)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--test-episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    expert = load_policy(EXPERT)
    opts = {k: v for k, v in expert.spec["extra"]["env_options"].items() if k not in ("n_robots", "n_goals", "terrain")}
    setting = dict(opts, n_robots=4, n_goals=3, terrain="cross_corridor", shaping=False)
    k_max = {"neighbors": 3, "goals": 3}
    rows_out = []
    # held-out labels: 8 expert-driven episodes on seeds no training round uses
    held = Recorder(expert, expert)
    run_episodes_batched(setting, held, 8, seed=90000)
    held_data, held_y = stack(held.rows, k_max)
    for encoder in args.encoders:
        rng = np.random.default_rng(args.seed)
        student = make_student(encoder, expert, args.seed)
        opt = Adam(student.ac.params, lr=args.lr)
        rows, t0 = [], time.perf_counter()
        for r in range(args.rounds + 1):
            rec = Recorder(expert if r == 0 else student, expert)
            run_episodes_batched(setting, rec, args.episodes, seed=20000 + 1000 * r)
            rows += rec.rows
            data, y = stack(rows, k_max)
            fit(student, opt, data, y, args.epochs, args.batch, rng)
            test = summarize(run_episodes_batched(setting, student, args.test_episodes, seed=1000))
            row = {"encoder": encoder, "round": r, "driver": "expert" if r == 0 else "student",
                   "samples": len(y), "train_mse": mse(student, data, y), "held_out_mse": mse(student, held_data, held_y),
                   "test_success": test["success_rate"], "test_ci_lo": test["success_ci95"][0],
                   "test_ci_hi": test["success_ci95"][1], "goals_reached": test["goals_reached_fraction"],
                   "completion_s": test["completion_time_mean_s"], "minutes": (time.perf_counter() - t0) / 60}
            rows_out.append(row)
            print(f"{encoder:6s} round {r} ({row['driver']:7s} drives): {len(y):7,d} samples, "
                  f"mse train {row['train_mse']:.5f} held-out {row['held_out_mse']:.5f}, "
                  f"test {test['success_rate']:.1%} [{test['success_ci95'][0]:.1%}, {test['success_ci95'][1]:.1%}], "
                  f"goals {test['goals_reached_fraction']:.1%}, {row['minutes']:.1f} min", flush=True)
            with open(out / "bc_probe.csv", "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=list(rows_out[0]))
                w.writeheader()
                w.writerows(rows_out)
        spec = dict(expert.spec, architecture=student.ac.spec(), entity_order=list(student.ac.config["entity_dims"]),
                    extra=dict(expert.spec["extra"], encoder=encoder, behaviour_cloned={
                        "expert": "checkpoints/navigation_gee.npz", "script": "reports/navigation/learner/round7/bc_probe.py",
                        "rounds": args.rounds, "episodes": args.episodes, "epochs": args.epochs, "seed": args.seed}))
        for k in ("iteration", "agent_steps", "env_steps", "elapsed_s", "kind", "rl_format_version", "format", "versions"):
            spec.pop(k, None)
        save_checkpoint(out / f"bc_{encoder}.npz", student.ac.params, spec)
    ref = summarize(run_episodes_batched(setting, expert, args.test_episodes, seed=1000))
    lines = ["Behaviour cloning of the shipped GEE policy (`bc_probe.py`, DAgger; written by the script).", "",
             f"Expert (`checkpoints/navigation_gee.npz`) on the same {args.test_episodes} test episodes: "
             f"{ref['success_rate']:.1%} success, {ref['goals_reached_fraction']:.1%} of the goals.", "",
             "| student | round | driver | samples | MSE train | MSE held-out | test success (95 %) | goals | completion (s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows_out:
        ct = "" if r["completion_s"] is None else f"{r['completion_s']:.1f}"
        lines.append(f"| {r['encoder']} | {r['round']} | {r['driver']} | {r['samples']:,} | {r['train_mse']:.5f} | "
                     f"{r['held_out_mse']:.5f} | {r['test_success']:.1%} [{r['test_ci_lo']:.1%}, "
                     f"{r['test_ci_hi']:.1%}] | {r['goals_reached']:.1%} | {ct} |")
    (out / "bc_probe.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
