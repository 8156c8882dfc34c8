"""Benchmark: ActorCritic forward+backward in NumPy, beside PyTorch CPU, at equal thread counts.

    python benchmarks/bench_gee.py [--repeats 30] [--threads 1 2]
    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_gee.py     # as the CLI and tests run

Network: 2 entity categories of K=8 entities with d=20 features, local
features L=30, GEE 20->64->32->16 (ELU), policy and value MLPs 128x3, action
dim 3; batch B=4096 agents. Same architecture in torch (when installed),
timed in the same run, interleaved, so the ratio is side by side.

Like for like: for each thread count T in ``--threads`` (default 1 and 2)
both libraries run with T threads, NumPy's OpenBLAS through
``mpc.blas_threads`` (which works after import, whatever
OPENBLAS_NUM_THREADS said) and torch through ``torch.set_num_threads``.
Also, per T, one robot's decision latency (B=1, 10 neighbours, forward +
Beta mean) and a rollout-sized matmul in NumPy.
Prints medians (and the 10-90 % range) in milliseconds, then the ratios.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from gee import ActorCritic
from mpc.blas_threads import blas_threads

B, K, D, L, M = 4096, 8, 20, 30, 3


def make_obs(rng, b, k, dtype):
    obs = {"local": rng.standard_normal((b, L)).astype(dtype)}
    for c in ("neighbors", "goals"):
        obs[c] = rng.standard_normal((b, k, D)).astype(dtype)
        obs[c + "_mask"] = np.ones((b, k), dtype=bool)
    return obs


def numpy_step(ac, obs, up):
    # as in training: parameter gradients only (torch's side computes none for its inputs either)
    ac.zero_grad()
    ac.forward(obs)
    ac.backward(up, input_grads=False)


def build_torch(torch, dtype):
    tdt = torch.float32 if dtype == np.float32 else torch.float64

    def mlp(sizes, out_act):
        layers = []
        for j in range(len(sizes) - 1):
            layers.append(torch.nn.Linear(sizes[j], sizes[j + 1], dtype=tdt))
            if j < len(sizes) - 2 or out_act:
                layers.append(torch.nn.ELU())
        return torch.nn.Sequential(*layers)

    enc = {c: mlp([D, 64, 32, 16], True) for c in ("neighbors", "goals")}
    policy, value = mlp([L + 32, 128, 128, 128, 2 * M], False), mlp([L + 32, 128, 128, 128, 1], False)
    params = [p for m in (*enc.values(), policy, value) for p in m.parameters()]

    def step(tobs, up):
        for p in params:
            p.grad = None
        feats = [tobs["local"]]
        for c, e in enc.items():
            x = tobs[c]
            h = e(x.reshape(-1, D)).reshape(x.shape[0], x.shape[1], -1)
            feats.append(h.masked_fill(~tobs[c + "_mask"][:, :, None], float("-inf")).amax(dim=1))
        f = torch.cat(feats, 1)
        z = policy(f)
        a = torch.nn.functional.softplus(z[:, :M]) + 1
        b = torch.nn.functional.softplus(z[:, M:]) + 1
        v = value(f)[:, 0]
        torch.autograd.backward([a, b, v], [up["alpha"], up["beta"], up["value"]])
    return step


def timeit(fn, repeats):
    fn()
    fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t) * 1e3)
    return np.array(ts)


def fmt(ts):
    return f"{np.median(ts):8.2f} ms  [{np.percentile(ts, 10):.2f}-{np.percentile(ts, 90):.2f}]"


def forward_backward(torch, rng, repeats):
    """Time both libraries on the B=4096 batch, float32 and float64; returns {dtype: ratio}."""
    ratios = {}
    for dtype in (np.float32, np.float64):
        ac = ActorCritic(L, {"neighbors": D, "goals": D}, M, dtype=dtype, seed=0)
        obs = make_obs(rng, B, K, dtype)
        up = {"alpha": rng.standard_normal((B, M)).astype(dtype),
              "beta": rng.standard_normal((B, M)).astype(dtype),
              "value": rng.standard_normal(B).astype(dtype)}
        np_times, th_times = [], []
        if torch is not None:
            tstep = build_torch(torch, dtype)
            tobs = {k: torch.from_numpy(v) for k, v in obs.items()}
            tup = {k: torch.from_numpy(v) for k, v in up.items()}
        # interleave the two so that machine noise hits both alike
        for _ in range(3):
            np_times.append(timeit(lambda: numpy_step(ac, obs, up), repeats // 3))
            if torch is not None:
                th_times.append(timeit(lambda: tstep(tobs, tup), repeats // 3))
        np_t = np.concatenate(np_times)
        line = f"  {np.dtype(dtype).name}: numpy {fmt(np_t)}"
        if torch is not None:
            th_t = np.concatenate(th_times)
            ratios[np.dtype(dtype).name] = np.median(np_t) / np.median(th_t)
            line += f" | torch {fmt(th_t)} | ratio numpy/torch {ratios[np.dtype(dtype).name]:.2f}"
        print(line)
    return ratios


def small_cases(rng):
    """One robot's decision and a rollout-sized matmul, NumPy only."""
    # one robot's decision: forward + Beta mean, B = 1, 10 neighbours, 1 goal set of 5
    ac = ActorCritic(L, {"neighbors": D, "goals": D}, M, dtype=np.float32, seed=0)
    obs1 = make_obs(rng, 1, 10, np.float32)

    def decide():
        out = ac.forward(obs1, with_value=False)
        return out["alpha"] / (out["alpha"] + out["beta"])
    ts = timeit(decide, 2000) * 1e3
    print(f"  one robot's decision (B=1, 10 neighbours, float32, forward + mean): "
          f"median {np.median(ts):.1f} us [{np.percentile(ts, 10):.1f}-{np.percentile(ts, 90):.1f}]")

    # A rollout-sized product: where BLAS threading hurts most on a busy machine.
    x = rng.standard_normal((64, 156)).astype(np.float32)
    w = rng.standard_normal((128, 156)).astype(np.float32)
    ts = timeit(lambda: x @ w.T, 500) * 1e3
    print(f"  small matmul 64x156 @ 156x128 (float32): median {np.median(ts):.1f} us "
          f"[{np.percentile(ts, 10):.1f}-{np.percentile(ts, 90):.1f}]")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2],
                        help="thread counts to compare at (each library gets the same)")
    args = parser.parse_args()
    if args.repeats < 3:
        parser.error(f"--repeats: expected at least 3, got {args.repeats}")
    if min(args.threads) < 1:
        parser.error(f"--threads: expected positive ints, got {args.threads}")
    try:
        import torch
    except ImportError:
        torch = None
    default_torch_threads = torch.get_num_threads() if torch else None
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', '(unset: all cores)')} "
          "at start; each block below sets both libraries' threads itself")
    print(f"numpy {np.__version__}, cores {os.cpu_count()}, torch "
          f"{torch.__version__ + f' (default {default_torch_threads} threads)' if torch else 'not installed'}")
    print(f"ActorCritic forward+backward, B={B}, 2 categories x K={K} x d={D}, L={L}, m={M}")
    rng = np.random.default_rng(0)
    ratios = {}
    for n in args.threads:
        with blas_threads(n) as n_libs:
            if torch is not None:
                torch.set_num_threads(n)
            blas = f"{n} (OpenBLAS libraries set: {n_libs})" if n_libs else "unchanged (no OpenBLAS found)"
            print(f"threads {n}: numpy BLAS {blas}, torch "
                  f"{torch.get_num_threads() if torch else '-'}")
            ratios[n] = forward_backward(torch, rng, args.repeats)
            small_cases(rng)
    if torch is not None:
        torch.set_num_threads(default_torch_threads)
        print("ratio numpy/torch at equal threads (median time; < 1: numpy faster):")
        for n, r in ratios.items():
            print(f"  {n} thread{'s' if n > 1 else ' '}: " + "   ".join(f"{k} {v:.2f}" for k, v in r.items()))


if __name__ == "__main__":
    main()
