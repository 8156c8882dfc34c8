"""The numbers of reports/packing/README.md: the first packing run's policies at iterations 600 and
1100, each on the same 100 full-range episodes with 4 robots and 4 boxes (no curriculum).

    OPENBLAS_NUM_THREADS=1 python reports/packing/first_run/evaluate.py
"""

import pathlib

import sim
from rl import evaluate, load_policy

HERE = pathlib.Path(__file__).resolve().parent
for it in (600, 1100):
    policy = load_policy(HERE / f"policy_it{it}.npz")
    venv = sim.make_vec("packing", n_envs=100, seed=7000, n_robots=4, n_boxes=4, curriculum=False)
    r = evaluate(policy, venv)      # the first episode of each of the 100 envs
    print(f"iteration {it}: success {r['success_rate']:.0%} over {r['episodes']} episodes, "
          f"team return {r['return_mean']:.1f}, length {r['length_mean']:.0f} decisions")
