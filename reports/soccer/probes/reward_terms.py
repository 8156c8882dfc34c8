"""Where a soccer policy's training return comes from: each reward term, summed with and without discount.

    OPENBLAS_NUM_THREADS=1 python reports/soccer/probes/reward_terms.py CKPT [CKPT ...] [--matches 40]

Each checkpoint plays ``--matches`` matches in the environment it was trained in (its saved
``env_options``: team sizes drawn from its ranges, its ball shaping), against still robots, with
sampled actions as in training (``--mean`` for the Beta mean). Per robot and match it sums every
term of ``info["reward_terms"]`` twice: undiscounted, as the trainer's ``return_mean`` column does,
and discounted by the shaping's ``reward_gamma`` from the match's start, the quantity PPO maximises.

Why both: the optional ball shaping is potential-based, ``gamma Phi' - Phi`` with ``Phi`` minus the
team's distance to (the point behind) the ball in metres. Discounted, it telescopes to ``-Phi(s_0)``
and cannot pay for anything the policy does; undiscounted, each step adds ``(1 - gamma) |Phi'|``,
about 0.01 per metre of distance per step, so a team that keeps away from the ball raises
``return_mean`` without raising what it is trained on.
"""

import argparse
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from rl import load_policy  # noqa: E402


def measure(path, matches, seed, mean):
    policy = load_policy(path)
    opts = dict(policy.spec["extra"]["env_options"])
    opts.update(opponent="still", record=False)
    gamma = float(opts.get("reward_gamma", 0.99))
    env = sim.make("soccer", seed=seed, **opts)
    rng = np.random.default_rng(seed)
    plain, disc, outcomes = {}, {}, []
    for _ in range(matches):
        obs, t, done = env.reset(), 0, False
        ep_plain, ep_disc = {}, {}
        while not done:
            u = policy.act(obs, deterministic=mean, rng=None if mean else rng)
            obs, _, term, trunc, info = env.step(u)
            for k, v in info["reward_terms"].items():
                v = np.asarray(v, float)
                ep_plain[k] = ep_plain.get(k, 0.0) + v
                ep_disc[k] = ep_disc.get(k, 0.0) + gamma ** t * v
            t += 1
            done = bool(np.any(term) or np.any(trunc))
        for k in ep_plain:                       # mean over the match's robots
            plain.setdefault(k, []).append(float(np.mean(ep_plain[k])))
            disc.setdefault(k, []).append(float(np.mean(ep_disc[k])))
        outcomes.append(info["outcome"])
    return plain, disc, outcomes


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--matches", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mean", action="store_true", help="Beta-mean actions (default: sampled, as in training)")
    args = ap.parse_args()
    if args.matches < 1:
        ap.error("--matches must be >= 1")
    kind = "Beta mean" if args.mean else "sampled actions"
    print(f"Against still robots, {args.matches} matches per checkpoint (seed {args.seed}, {kind}), "
          "its training env options; per robot and match, mean over matches. Written by `reward_terms.py`.\n")
    for path in args.checkpoints:
        plain, disc, outcomes = measure(path, args.matches, args.seed, args.mean)
        wins = sum(o == "win" for o in outcomes)
        print(f"`{path}`: {wins} wins of {len(outcomes)}\n")
        print("| term | undiscounted sum | discounted sum |")
        print("|---|---|---|")
        for k in plain:
            print(f"| {k} | {np.mean(plain[k]):.3f} | {np.mean(disc[k]):.3f} |")
        tp = np.sum([plain[k] for k in plain], axis=0)
        td = np.sum([disc[k] for k in disc], axis=0)
        print(f"| **all** | {tp.mean():.3f} | {td.mean():.3f} |\n")


if __name__ == "__main__":
    main()
