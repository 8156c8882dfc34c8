"""sim centroid task: spaces and frames, reward terms, success and metrics, seeding, the batch
protocol, bad input, the scripted P-controller and the MPC closed loop through pymunk."""

import math

import numpy as np
import pytest

import sim
from mpc import CentroidMPC, MPCConfig
from multientity.mpc_driver import CentroidPController, MPCController, arc_command, run_episode, run_mpc_episode
from sim.centroid import DEFAULT_SCALES, reward_terms
from sim.world import CMD_HIGH, world_to_body


def cen(**kw):
    kw.setdefault("seed", 0)
    kw.setdefault("record", False)
    return sim.make("centroid", **kw)


# ---- make / options ---------------------------------------------------------------
@pytest.mark.parametrize("opts,match", [
    (dict(n_robots=0), "n_robots"), (dict(n_robots=17), "n_robots"), (dict(n_robots=(3, 2)), "n_robots"),
    (dict(spawn_distance=(15.0, 5.0)), "spawn_distance"), (dict(spawn_distance=5.0), "spawn_distance"),
    (dict(spawn_separation=1.0), "spawn_separation"), (dict(min_distance=-1.0), "min_distance"),
    (dict(success_radius=0.0), "success_radius"), (dict(time_limit_s=float("nan")), "time_limit_s"),
    (dict(settle_hold_s=0.0), "settle_hold_s"), (dict(reward_scales={"bogus": 1.0}), "reward_scales"),
    (dict(cluster_radius=-2.0), "cluster_radius"), (dict(n_robot=3), "unknown option"),
    (dict(comm_radius=0.0), "comm_radius"), (dict(comm_radius=float("inf")), "comm_radius"),
    (dict(comm_radius="far"), "comm_radius"),
])
def test_bad_options_raise_naming_the_option(opts, match):
    with pytest.raises(ValueError, match=match):
        sim.make("centroid", **opts)


def test_cluster_too_small_for_the_robots_raises():
    env = cen(n_robots=6, cluster_radius=1.0)
    with pytest.raises(ValueError, match="cluster_radius"):
        env.reset()


# ---- observations and frames ------------------------------------------------------
@pytest.mark.parametrize("R", [1, 3, 6])
def test_observation_shapes_match_declared_dims(R):
    env = cen(n_robots=R)
    obs = env.reset()
    assert env.n_agents == R and env.local_dim == 10 and env.entity_dims == {"neighbors": 6}
    assert obs["local"].shape == (R, 10)
    assert obs["neighbors"].shape == (R, R - 1, 6)
    assert obs["neighbors_mask"].shape == (R, R - 1) and obs["neighbors_mask"].dtype == bool
    assert obs["neighbors_mask"].all()
    assert env.action_dim == 3 and np.array_equal(env.action_high, [2.0, 1.0, 1.5])
    assert np.array_equal(env.action_low, -env.action_high) and env.max_steps == 450


def test_neighbour_ahead_at_plus_x_and_goal_and_centroid_in_body_frame():
    env = cen()
    # robot 0 at the origin facing +y (north); robot 1 3 m north of it facing -x (west); goal 5 m west
    obs = env.reset_to([[0.0, 0.0], [0.0, 3.0]], [np.pi / 2, np.pi], [-5.0, 0.0])
    n0 = obs["neighbors"][0, 0]
    assert np.allclose(n0[0:2], [3.0, 0.0], atol=1e-12)                  # straight ahead: +x
    assert np.allclose(n0[2:4], [0.0, 1.0], atol=1e-12)                  # relative heading +90 deg
    assert np.allclose(n0[4:6], 0.0)                                     # both at rest
    n1 = obs["neighbors"][1, 0]
    assert np.allclose(n1[0:2], [0.0, 3.0], atol=1e-12)                  # facing west, south is its left
    assert np.allclose(n1[2:4], [0.0, -1.0], atol=1e-12)
    # centroid (0, 1.5): goal - centroid = (-5, -1.5) world; robot 0 faces north: forward = +y, left = -x
    loc = obs["local"]
    assert np.allclose(loc[0, 3:5], [-1.5, 5.0], atol=1e-12)
    assert np.allclose(loc[1, 3:5], [5.0, 1.5], atol=1e-12)              # facing west: forward = -x
    assert np.allclose(loc[0, 5:7], [1.5, 0.0], atol=1e-12)              # centroid 1.5 m ahead of robot 0
    assert np.allclose(loc[1, 5:7], [0.0, 1.5], atol=1e-12)              # ... and to robot 1's left
    assert np.allclose(loc[:, 0:3], 0.0) and np.allclose(loc[:, 7:9], 0.0) and np.allclose(loc[:, 9], 1.0)
    # robot 1 drives forward (west) at 1 m/s
    for _ in range(5):
        obs, *_ = env.step(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    w = env.world
    assert np.allclose(obs["local"][1, 0:2], [1.0, 0.0], atol=1e-3)      # own body velocity
    assert np.allclose(obs["neighbors"][0, 0, 4:6], [0.0, 1.0], atol=1e-3)   # moving to robot 0's left
    assert np.allclose(obs["local"][0, 7:9], world_to_body(w.robot_vel.mean(0), w.robot_yaw[0]))
    assert np.allclose(obs["local"][0, 7:9], [0.0, 0.5], atol=1e-3)      # the centroid moves west at 0.5
    assert obs["local"][0, 9] == pytest.approx(1 - 5 / 450)


def test_comm_radius_masks_far_neighbours():
    env = cen(comm_radius=5.0)
    obs = env.reset_to([[0, 0], [3, 0], [10, 0]], [0, 0, 0], [20, 0])
    assert obs["neighbors_mask"][0].tolist() == [True, False]
    assert np.all(obs["neighbors"][0, 1] == 0)


# ---- spawn -----------------------------------------------------------------------------
def test_spawn_centroid_5_to_15_m_from_goal_pairs_apart_and_counts_in_range():
    env = cen(n_robots=(1, 6))
    counts = set()
    for s in range(12):
        env.reset(seed=s)
        p = env.world.robot_pos
        counts.add(env.n_agents)
        d = np.hypot(*(p.mean(0) - env.goal))
        assert 5.0 - 1e-9 <= d <= 15.0 + 1e-9
        assert env.episode_metrics()["initial_error_m"] == pytest.approx(d)
        if len(p) > 1:
            dd = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1))[np.triu_indices(len(p), 1)]
            assert dd.min() >= 2.0 - 1e-12                        # spawn_separation (>= 1.6 m)
    assert counts <= set(range(1, 7)) and len(counts) >= 4


# ---- rewards, term by term -------------------------------------------------------------
def test_reward_terms_on_constructed_situations():
    dt = 0.1
    acts = np.array([[2.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 0.0]])
    t = reward_terms(5.0, 4.8, np.array([True, True, False]), acts, success=False, dt=dt)
    assert t["progress"] == pytest.approx(0.2)                             # centroid 0.2 m closer
    assert t["tracking"] == pytest.approx(2.0 * dt * math.exp(-(4.8 / 0.25) ** 2))
    assert t["termination"] == 0.0
    assert t["collision"] == pytest.approx(-5.0 * dt * 2 / 3)              # 2 of 3 robots too close
    assert t["action"] == pytest.approx(-0.01 * dt * (1.0 + 1.0) / 3)      # |a / a_max|^2 averaged
    t2 = reward_terms(0.1, 0.1, np.zeros(1, bool), np.zeros((1, 3)), success=True, dt=dt)
    assert t2["progress"] == 0.0 and t2["termination"] == 10.0 and t2["collision"] == 0.0
    assert t2["tracking"] == pytest.approx(2.0 * dt * math.exp(-0.16))     # 0.1 m: 0.85 of the maximum
    t3 = reward_terms(1.0, 1.5, np.zeros(2, bool), np.zeros((2, 3)), False, dt=dt,
                      scales={"progress": 2.0, "tracking": 0.0})
    assert t3["progress"] == pytest.approx(-1.0) and t3["tracking"] == 0.0  # moving away is negative
    assert set(t) == set(DEFAULT_SCALES)


def test_collision_term_and_counts_in_the_env():
    env = cen()
    # two robots 1.65 m apart facing each other, driving together at 2 m/s: below 1.6 m within 0.1 s
    env.reset_to([[-0.825, 0.0], [0.825, 0.0]], [0.0, np.pi], [0.0, 5.0])
    obs, r, te, tr, info = env.step(np.array([[2.0, 0.0, 0.0], [2.0, 0.0, 0.0]]))
    assert info["too_close"].tolist() == [True, True] and info["collisions"] == 1
    assert info["reward_terms"]["collision"] == pytest.approx(-5.0 * 0.1)
    assert info["reward_terms"]["action"] == pytest.approx(-0.01 * 0.1 * 1.0)
    assert info["min_distance_m"] < 1.6 and info["step_min_distance_m"] == info["min_distance_m"]
    assert r[0] == pytest.approx(sum(info["reward_terms"].values())) and np.all(r == r[0])
    assert not te.any() and not tr.any()                                   # no early end by default
    env2 = cen(terminate_on_collision=True)
    env2.reset_to([[-0.825, 0.0], [0.825, 0.0]], [0.0, np.pi], [0.0, 0.0])
    obs, r, te, tr, info = env2.step(np.array([[2.0, 0.0, 0.0], [2.0, 0.0, 0.0]]))
    assert te.all() and not info["success"]                                # centroid on goal, but too close


def test_collision_margin_penalises_before_the_constraint_but_is_not_a_collision():
    """collision_margin moves where the penalty starts, not what counts as a collision or failure."""
    still = np.zeros((2, 3))
    env = cen(collision_margin=0.2)
    env.reset_to([[-0.85, 0.0], [0.85, 0.0]], [0.0, 0.0], [0.0, 0.0])     # 1.7 m: inside 1.6 + 0.2 m
    obs, r, te, tr, info = env.step(still)
    assert info["reward_terms"]["collision"] == pytest.approx(-5.0 * 0.1)  # both robots penalised
    assert not info["too_close"].any() and info["collisions"] == 0 and info["success"]
    plain = cen()
    plain.reset_to([[-0.85, 0.0], [0.85, 0.0]], [0.0, 0.0], [0.0, 0.0])
    assert plain.step(still)[4]["reward_terms"]["collision"] == 0.0        # default margin 0: no penalty
    env.reset_to([[-0.95, 0.0], [0.95, 0.0]], [0.0, 0.0], [0.0, 0.0])     # 1.9 m: outside the margin
    assert env.step(still)[4]["reward_terms"]["collision"] == 0.0
    ended = cen(collision_margin=0.2, terminate_on_collision=True)          # the margin never ends an episode
    ended.reset_to([[-0.85, 0.0], [0.85, 0.0]], [0.0, 0.0], [0.0, 0.0])
    assert not ended.step(still)[2].any()
    for bad in (-0.1, float("nan"), "0.2", None):
        with pytest.raises(ValueError, match="collision_margin"):
            cen(collision_margin=bad)


def test_ramp_collision_shape_grows_linearly_as_a_pair_closes_in():
    """collision_shape="ramp": a robot's share is (1.6 + M - d) / M clipped to [0, 1], d its nearest
    neighbour's distance, so 0 at the margin's edge, 1/2 half way in, 1 at 1.6 m; not a collision."""
    still = np.zeros((3, 3))
    goal = [0.0, 2.0]
    # robots 0 and 1 are 1.7 m apart (half way into a 0.2 m margin), robot 2 is 2.7 m from robot 1
    pos, yaw = [[-0.85, 0.0], [0.85, 0.0], [0.85, 2.7]], [0.0, 0.0, 0.0]
    ramp = cen(collision_margin=0.2, collision_shape="ramp")
    ramp.reset_to(pos, yaw, goal)
    _, r, *_, info = ramp.step(still)
    assert info["reward_terms"]["collision"] == pytest.approx(-5.0 * 0.1 * (0.5 + 0.5 + 0.0) / 3)
    assert not info["too_close"].any() and info["collisions"] == 0
    step = cen(collision_margin=0.2)                                       # the step form: both count fully
    step.reset_to(pos, yaw, goal)
    assert step.step(still)[4]["reward_terms"]["collision"] == pytest.approx(-5.0 * 0.1 * 2 / 3)
    own = cen(collision_margin=0.2, collision_shape="ramp", collision_credit="own")
    own.reset_to(pos, yaw, goal)
    _, r_own, *_, i_own = own.step(still)
    rest = r[0] - info["reward_terms"]["collision"]
    assert r_own == pytest.approx([rest - 0.25, rest - 0.25, rest])         # each pays its own share
    for d, share in ((1.5, 1.0), (1.6, 1.0), (1.75, 0.25), (1.8, 0.0), (2.5, 0.0)):
        ramp.reset_to([[-d / 2, 0.0], [d / 2, 0.0]], [0.0, 0.0], goal)
        got = ramp.step(still[:2])[4]["reward_terms"]["collision"]
        assert got == pytest.approx(-5.0 * 0.1 * share, abs=1e-9), d
    lone = cen(collision_margin=0.2, collision_shape="ramp", n_robots=1)      # no neighbour: no cost
    lone.reset_to([[0.0, 0.0]], [0.0], goal)
    assert lone.step(still[:1])[4]["reward_terms"]["collision"] == 0.0
    with pytest.raises(ValueError, match="collision_shape must be"):
        cen(collision_shape="linear")
    with pytest.raises(ValueError, match="needs collision_margin > 0"):
        cen(collision_shape="ramp")


def test_own_collision_credit_charges_only_the_robots_that_came_too_close():
    """collision_credit="own": the close pair pays scale * dt each, the far robot nothing; the mean
    over robots (the logged term and the episode return) is the team form's value."""
    pos, yaw, goal = [[-0.7, 0.0], [0.7, 0.0], [0.0, 6.0]], [0.0, 0.0, 0.0], [0.0, 2.0]
    still = np.zeros((3, 3))
    team, own = cen(), cen(collision_credit="own")
    team.reset_to(pos, yaw, goal)
    own.reset_to(pos, yaw, goal)
    _, r_team, *_, i_team = team.step(still)
    _, r_own, *_, i_own = own.step(still)
    assert i_team["too_close"].tolist() == [True, True, False]
    assert np.all(r_team == r_team[0])                                      # shared
    assert i_own["reward_terms"] == pytest.approx(i_team["reward_terms"])
    assert i_team["reward_terms"]["collision"] == pytest.approx(-5.0 * 0.1 * 2 / 3)
    rest = r_team[0] - i_team["reward_terms"]["collision"]                  # every other term is shared
    assert r_own == pytest.approx([rest - 0.5, rest - 0.5, rest])
    assert r_own.mean() == pytest.approx(r_team[0]) and own.ep_return == pytest.approx(team.ep_return)
    # not shrinking with team size: a close pair of ten robots pays as much per robot as a pair of two
    pair = cen(collision_credit="own")
    pair.reset_to(pos[:2], yaw[:2], goal)
    _, r_pair, *_, i_pair = pair.step(still[:2])
    assert r_pair - (r_pair.mean() - i_pair["reward_terms"]["collision"]) == pytest.approx([-0.5, -0.5])
    with pytest.raises(ValueError, match="collision_credit"):
        cen(collision_credit="shared")


# ---- success, episode end, metrics --------------------------------------------------------
def test_success_needs_centroid_within_0_1_m_at_the_end_and_no_collision():
    env = cen(time_limit_s=0.5)
    env.reset_to([[-1.5, 0.0], [1.5, 0.0]], [0.0, 0.0], [0.05, 0.0])       # centroid 0.05 m from goal
    for k in range(5):
        obs, r, te, tr, info = env.step(np.zeros((2, 3)))
        assert info["reward_terms"]["termination"] == (10.0 if k == 4 else 0.0)
    assert tr.all() and not te.any() and info["success"]                    # time limit: truncated
    assert info["settling_time_s"] == 0.0 and info["tracking_error_m"] == pytest.approx(0.05)
    with pytest.raises(ValueError, match="reset"):
        env.step(np.zeros((2, 3)))
    env.reset_to([[-1.5, 0.0], [1.5, 0.0]], [0.0, 0.0], [0.2, 0.0])        # 0.2 m off: failure
    for _ in range(5):
        obs, r, te, tr, info = env.step(np.zeros((2, 3)))
    assert tr.all() and not info["success"] and math.isnan(info["settling_time_s"])
    env.reset_to([[-0.7, 0.0], [0.7, 0.0]], [0.0, 0.0], [0.0, 0.0])        # on goal but 1.4 m apart
    for _ in range(5):
        obs, r, te, tr, info = env.step(np.zeros((2, 3)))
    assert tr.all() and not info["success"] and info["collisions"] == 5
    env = cen(settle_hold_s=0.3)                                            # early end once settled
    env.reset_to([[-1.5, 0.0], [1.5, 0.0]], [0.0, 0.0], [0.0, 0.0])
    ends = [env.step(np.zeros((2, 3)))[2][0] for _ in range(3)]
    assert ends == [False, False, True] and env.episode_metrics()["success"]


def test_metrics_on_constructed_error_sequences():
    env = cen(tracking_window_s=0.2)
    env.reset_to([[0.0, 0.0]], [0.0], [1.0, 0.0])
    env.errors = [1.0, 0.5, 0.05, 0.2, 0.08, 0.05, 0.03]                   # t = 0, 0.1, ..., 0.6 s
    m = env.episode_metrics()
    assert m["settling_time_s"] == pytest.approx(0.4)                       # inside from t = 0.4 s on
    assert m["tracking_error_m"] == pytest.approx(0.04)                     # mean of the last 0.2 s
    assert m["success"] and m["final_error_m"] == 0.03 and m["initial_error_m"] == 1.0
    env.errors = [0.05, 0.02, 0.12]
    assert math.isnan(env.episode_metrics()["settling_time_s"]) and not env.episode_metrics()["success"]
    env.errors = [0.05, 0.02]
    assert env.episode_metrics()["settling_time_s"] == 0.0


def test_metrics_on_a_driven_trajectory():
    env = cen()
    # robot 0 drives 1 s forward (+x) at 1 m/s then stops; robot 1 waits 3 m to the side
    env.reset_to([[-1.0, 0.0], [-1.0, 3.0]], [0.0, 0.0], [0.0, 1.5])
    p0 = env.world.robot_pos.copy()
    for k in range(20):
        obs, r, te, tr, info = env.step(np.array([[1.0 if k < 10 else 0.0, 0, 0], [0, 0, 0]]))
    p1 = env.world.robot_pos
    c0, c1 = p0.mean(0), p1.mean(0)
    assert p1[0, 0] - p0[0, 0] == pytest.approx(1.0, abs=0.1) and np.allclose(p1[1], p0[1])
    assert info["centroid_travel_m"] == pytest.approx(np.hypot(*(c1 - c0)), rel=1e-9)   # straight path
    assert info["min_distance_m"] == pytest.approx(3.0)                     # they only moved apart
    assert info["centroid_error_m"] == pytest.approx(np.hypot(*(c1 - env.goal)))
    assert info["length"] == 20 and info["time_s"] == pytest.approx(2.0) and info["collisions"] == 0


# ---- bad input, reproducibility, batch -------------------------------------------------------
def test_bad_actions_raise_and_env_stays_usable():
    env = cen(n_robots=2)
    env.reset(seed=1)
    for bad in (np.zeros((3, 3)), np.zeros((2, 2)), np.full((2, 3), np.nan), np.array([[np.inf, 0, 0], [0, 0, 0]])):
        with pytest.raises(ValueError, match="actions"):
            env.step(bad)
    assert env.steps == 0
    env.step(np.full((2, 3), 9.0))                                          # out of range: clipped
    assert np.array_equal(env.world._cmd, np.tile(CMD_HIGH, (2, 1)))
    for args, match in ((([[0, 0]], [0, 0], [0, 0]), "robot_yaw"), (([[0, 0]], [0], [0, 0, 0]), "goal"),
                        (([[np.nan, 0]], [0], [0, 0]), "robot_pos")):
        with pytest.raises(ValueError, match=match):
            env.reset_to(*args)


def _rollout(env, seed, n=25):
    obs = env.reset(seed=seed)
    rng = np.random.default_rng(7)
    out = [obs["local"].copy()]
    for _ in range(n):
        obs, r, te, tr, info = env.step(rng.uniform(env.action_low, env.action_high, (env.n_agents, 3)))
        out += [obs["local"].copy(), obs["neighbors"].copy(), r.copy(), env.world.robot_pos.copy()]
    return out


def test_same_seed_same_actions_identical_trajectory():
    a = _rollout(cen(n_robots=4), seed=5)
    env = cen(n_robots=4)
    _rollout(env, seed=9)
    b = _rollout(env, seed=5)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    c = _rollout(env, seed=6)
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


def test_vec_env_protocol_slots_autoreset_final_obs_metrics_and_seeding():
    venv = sim.make_vec("centroid", n_envs=3, seed=4, n_robots=(1, 4), time_limit_s=0.3)
    assert venv.max_agents == 4 and venv.n_slots == 12 and venv.action_dim == 3 and venv.local_dim == 10
    obs = venv.reset()
    counts = [e.n_agents for e in venv.envs]
    assert obs["agent_mask"].tolist() == sum(([True] * c + [False] * (4 - c) for c in counts), [])
    assert obs["neighbors"].shape == (12, max(counts) - 1, 6)
    single = sim.make("centroid", seed=np.random.SeedSequence([4, 2]), n_robots=(1, 4), time_limit_s=0.3)
    assert np.array_equal(obs["local"][8:8 + single.reset()["local"].shape[0]], single._obs()["local"])
    for k in range(3):
        a = np.zeros((12, 3))
        a[~obs["agent_mask"]] = np.nan                                      # inactive rows ignored
        prev = obs["agent_mask"].copy()
        obs, r, te, tr, info = venv.step(a)
    assert tr[prev].all() and not te.any() and len(info["episodes"]) == 3
    ep = info["episodes"][0]
    assert {"env", "return", "length", "success", "tracking_error_m", "settling_time_s", "centroid_travel_m",
            "min_distance_m", "collisions"} <= set(ep) and ep["length"] == 3
    assert np.allclose(info["final_obs"]["local"][prev][:, 9], 0.0)        # time left: 0 at the end
    assert np.allclose(obs["local"][obs["agent_mask"]][:, 9], 1.0)         # auto-reset: a new episode


# ---- controllers through pymunk -----------------------------------------------------------------
def test_p_controller_solves_the_task_keeping_the_formation():
    env = cen(n_robots=(3, 6))
    for seed in (0, 1):
        log = run_episode(CentroidPController(), env, seed=seed)
        assert log["success"] and log["collisions"] == 0 and log["min_distance_m"] >= 2.0 - 0.01
        assert log["settling_time_s"] < 30.0 and log["tracking_error_m"] < 1e-3
        assert log["centroid_error"].shape == (451,) and log["commands"].shape == (450, env.n_agents, 3)
    with pytest.raises(ValueError, match="kp"):
        CentroidPController(kp=0.0)
    with pytest.raises(ValueError, match="v_max"):
        CentroidPController(v_max=2.0)


@pytest.mark.parametrize("R,seed", [(2, 1), (2, 2), (4, 1), (4, 2)])
def test_mpc_closed_loop_through_pymunk_is_safe_within_bounds_and_settles(R, seed):
    # paper's MPC (N = 30, dt = 1/30 s) solved every 0.1 s decision, plans 1.8 m apart (rho_margin 0.1)
    env = cen(n_robots=R, settle_hold_s=1.0, time_limit_s=20.0)
    log = run_mpc_episode(env, seed=seed)
    assert log["min_distance_m"] >= 1.6 - 0.01 and log["collisions"] == 0
    assert np.all(np.abs(log["commands"]) <= CMD_HIGH + 1e-12)
    assert np.all(np.abs(log["body_velocity"]) <= CMD_HIGH + 0.01)          # tracked, never beyond
    assert log["success"] and np.isfinite(log["settling_time_s"]) and log["settling_time_s"] < 15.0
    assert log["centroid_error"][-10:].max() <= 0.1
    assert not any(s.startswith(("failed", "constraint_violation")) or "fallback" in s for s in log["status"])
    assert log["solve_ms"].shape == log["act_ms"].shape == (log["length"],)
    assert log["centroid_travel_m"] >= log["initial_error_m"] - 0.1


def test_mpc_controller_options_and_errors():
    env = cen(n_robots=2)
    env.reset(seed=0)
    c = MPCController(env)
    a = c.act()
    assert a.shape == (2, 3) and np.all(np.abs(a) <= CMD_HIGH)
    assert c.ctrl.N == 30 and c.ctrl.dt == pytest.approx(1 / 30) and c.ctrl.rho == pytest.approx(0.9)
    with pytest.raises(ValueError, match="command"):
        MPCController(env, command="max")
    with pytest.raises(ValueError, match="3 robots"):
        MPCController(env, CentroidMPC(3)).act()
    with pytest.raises(ValueError, match="control period"):
        MPCController(env, dt=0.04).act()
    mine = MPCController(env, config=MPCConfig(rho=1.0, maxiter=20))     # rho_margin on top of the config's rho
    mine.act()
    assert mine.ctrl.rho == pytest.approx(1.1) and mine.ctrl.maxiter == 20


def test_arc_command_lands_on_the_planned_pose():
    # Integrate the held body-frame command finely (unicycle kinematics) and
    # check it ends where the plan said, also when turning at the yaw limit.
    rng = np.random.default_rng(0)
    p0, yaw0 = rng.uniform(-5, 5, (4, 2)), rng.uniform(-np.pi, np.pi, 4)
    T = 0.1
    dyaw = np.array([0.0, 0.15, -0.15, 0.07])                  # up to 1.5 rad/s for 0.1 s
    p1 = p0 + rng.uniform(-0.2, 0.2, (4, 2))
    cmd = arc_command(p0, yaw0, p1, yaw0 + dyaw, T)
    n = 20000
    p, yaw = p0.copy(), yaw0.copy()
    for _ in range(n):                                          # midpoint rule
        ym = yaw + cmd[:, 2] * T / (2 * n)
        c, s = np.cos(ym), np.sin(ym)
        p += np.column_stack([c * cmd[:, 0] - s * cmd[:, 1], s * cmd[:, 0] + c * cmd[:, 1]]) * T / n
        yaw += cmd[:, 2] * T / n
    np.testing.assert_allclose(p, p1, atol=1e-9)
    np.testing.assert_allclose(yaw, yaw0 + dyaw, atol=1e-12)
    # the old "rotate the mean world velocity by the start yaw" misses by ~mm when turning
    vw = (p1 - p0) / T
    c, s = np.cos(yaw0), np.sin(yaw0)
    old = np.column_stack([c * vw[:, 0] + s * vw[:, 1], -s * vw[:, 0] + c * vw[:, 1]])
    assert np.abs(old[1:3] - cmd[1:3, :2]).max() > 1e-3
