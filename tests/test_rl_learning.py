"""Beta-PPO with the GEE learns the point-mass task (small CI budget).

The full-budget version (>= 95 % success) is the documented command in
benchmarks/bench_rl.py; this test asserts a clear margin over the untrained
policy after 80 iterations of 32 environments x 24 decisions (about 120k
agent-steps; ~25 s here), evaluated deterministically on 100 unseen episodes.
The run is seeded, but the CPU's SIMD kernels round differently from one
machine to the next and a training run amplifies that: at 40 iterations one
machine gave >= 70 % and an AVX-512 one 51 % (60 iterations: 71 %, 80: 90 %),
so the budget sits well past the steep part of the learning curve.
"""


from rl import PPOConfig, evaluate, train
from rl.pointmass import PointMassVecEnv
from rl.policy import Policy


def test_point_mass_is_learned_with_a_small_budget(tmp_path):
    from gee import ActorCritic
    net = {}  # gee's default sizes: GEE (64, 32) -> 16, policy and value MLPs (128, 128, 128)
    env = PointMassVecEnv(n_envs=32, seed=0)
    s = train(env, tmp_path, iterations=80, config=PPOConfig(), network=net, seed=0, verbose=False, plot=False)
    eval_env = dict(n_envs=100, seed=12345)  # episodes never seen in training
    trained = evaluate(Policy(s["ac"], env.action_low, env.action_high), PointMassVecEnv(**eval_env))
    untrained_ac = ActorCritic(local_dim=3, entity_dims=env.entity_dims, action_dim=2, seed=0, **net)
    untrained = evaluate(Policy(untrained_ac, env.action_low, env.action_high), PointMassVecEnv(**eval_env))
    print("trained", trained, "untrained", untrained)
    assert untrained["success_rate"] <= 0.1
    assert trained["success_rate"] >= 0.7
    assert trained["return_mean"] >= untrained["return_mean"] + 1.0
