"""The box-packing task (sim/packing.py, sim/packing_reward.py): spawn, physics, reward, observation,
curriculum, seeding, batched stepping, errors, the lingering loophole, and a training smoke run."""

import math

import numpy as np
import pytest

import sim
from sim.packing import (BOX_RADIUS, ROBOT_RADIUS, SPAWN_GAP, PackingEnv, observe_batch, reward_terms,
                         spawn)
from sim.packing_reward import DEFAULT_SCALES, FAITHFUL
from vec_helpers import assert_batched_equals_single


def pack(**kw):
    kw.setdefault("seed", 0)
    return sim.make("packing", **kw)


def _zeros(env):
    return np.zeros((env.n_agents, 3))


# ---- spawn ---------------------------------------------------------------------------
def test_spawn_ranges_boxes_outside_the_site_and_no_overlaps():
    rng = np.random.default_rng(0)
    for R, B in [(1, 1), (4, 4), (10, 10)]:
        for _ in range(20):
            rp, ry, bp, by = spawn(rng, R, B)
            dr, db = np.hypot(*rp.T), np.hypot(*bp.T)
            assert rp.shape == (R, 2) and ry.shape == (R,) and bp.shape == (B, 2) and by.shape == (B,)
            assert np.all((dr >= 2.0) & (dr <= 10.0)) and np.all((db > 1.5) & (db <= 10.0))
            p = np.vstack([rp, bp])
            rad = np.r_[np.full(R, ROBOT_RADIUS), np.full(B, BOX_RADIUS)]
            gap = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1)) - rad[:, None] - rad[None]
            gap[np.diag_indices(R + B)] = np.inf
            assert gap.min() >= SPAWN_GAP
    # the distances fill the ranges (uniform draws, not a fixed ring)
    d = np.concatenate([np.hypot(*spawn(rng, 4, 4)[2].T) for _ in range(200)])
    assert d.min() < 2.5 and d.max() > 9.5
    with pytest.raises(ValueError, match="cannot hold"):
        spawn(rng, 10, 10, robot_distance=(2.0, 2.0), box_distance=(1.5, 2.0))


def test_env_episode_counts_and_physics_start_without_contacts():
    env = pack(n_robots=(1, 4), n_boxes=(1, 4))
    seen = set()
    for _ in range(30):
        env.reset()
        w = env.world
        seen.add((env.n_agents, env.n_boxes))
        assert len(w.robots) == env.n_agents and len(w.boxes) == env.n_boxes
        assert not env.in_site.any()
        env.step(_zeros(env))
        assert not w.contact_robot_robot.any() and not w.contact_robot_box.any()
    assert {r for r, _ in seen} == {1, 2, 3, 4} and {b for _, b in seen} == {1, 2, 3, 4}
    env = pack(n_robots=3, n_boxes=2)
    env.reset()
    assert (env.n_agents, env.n_boxes) == (3, 2)


# ---- physics, success, time-out ------------------------------------------------------------
def test_a_box_pushed_into_the_site_counts_and_success_ends_the_episode():
    """A robot facing +x pushes a box from 2.2 m west of the site centre towards it."""
    env = pack(time_limit_s=20.0)
    env.reset_to([[-3.0, 0.0]], [0.0], [[-2.2, 0.0]])
    assert not env.in_site.any()
    for k in range(100):
        obs, r, te, tr, info = env.step(np.array([[1.0, 0.0, 0.0]]))
        if te[0]:
            break
    assert te[0] and not tr[0] and info["success"] and info["boxes_in_site"] == 1
    assert np.hypot(*env.world.box_pos[0]) <= 1.5
    assert info["completion_time_s"] == pytest.approx((k + 1) * 0.1)
    assert info["reward_terms"]["termination"] == 5.0
    assert env.episode_metrics()["success"] and env.episode_metrics()["goals_reached"] == 1
    with pytest.raises(ValueError, match="reset"):
        env.step(np.zeros((1, 3)))


def test_success_needs_every_box_and_time_limit_truncates():
    env = pack(time_limit_s=1.0)
    env.reset_to([[5.0, 5.0]], [0.0], [[0.2, 0.0], [-6.0, 0.0]])        # one box in, one far out
    assert env.in_site.tolist() == [True, False]
    for k in range(10):
        obs, r, te, tr, info = env.step(np.zeros((1, 3)))
        assert info["boxes_in_site"] == 1 and info["n_boxes"] == 2
        assert not te[0] and tr[0] == (k == 9)
    assert not info["success"] and math.isnan(info["completion_time_s"])
    m = env.episode_metrics()
    assert m["length"] == 10 and not m["success"] and (m["goals_reached"], m["n_goals"]) == (1, 2)


# ---- reward -----------------------------------------------------------------------------
def test_every_reward_term_on_a_constructed_situation():
    """Two robots 0.8 m apart, three boxes: one in the site at 0.5 m, one at 2 m moving towards
    the site at 1 m/s, one at 3 m moving sideways."""
    dt = 0.1
    rp = np.array([[4.0, 0.0], [4.0, 0.8]])
    bp = np.array([[0.5, 0.0], [0.0, 2.0], [-3.0, 0.0]])
    bv = np.array([[0.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
    t = reward_terms(rp, bp, bv, False, dt=dt, shaping=False)
    assert set(t) == set(FAITHFUL)
    assert t["termination"] == 0.0
    assert t["progress"] == pytest.approx(0.25 * dt * 1 / 3)
    assert t["box_velocity"] == pytest.approx(0.1 * dt * 1.0)
    assert t["box_position"] == pytest.approx(0.5 * dt * (math.exp(-0.25) + math.exp(-4) + math.exp(-9)))
    assert t["neighbor"] == pytest.approx(-1.0 * dt * 2 / 2)
    assert reward_terms(rp, bp, bv, True, dt=dt, shaping=False)["termination"] == 5.0
    # robots 1.2 m apart: no neighbour penalty; one robot alone neither
    assert reward_terms(rp + [[0, -0.4], [0, 0]], bp, bv, False, shaping=False)["neighbor"] == 0.0
    # offset: each term minus its maximum
    o = reward_terms(rp, bp, bv, False, dt=dt, shaping=False, reward_form="offset")
    assert o["progress"] == pytest.approx(0.25 * dt * (1 / 3 - 1))
    assert o["box_position"] == pytest.approx(t["box_position"] - 0.5 * dt * 3)
    assert o["box_velocity"] == pytest.approx(0.1 * dt * ((0 - 2) + (1 - 2) + (0 - 2)))
    assert o["neighbor"] == t["neighbor"]
    # shaping: the robots walk 1 m towards the nearest open box, which moves 0.5 m towards the site
    before_r, before_b = rp + [[1.0, 0.0], [1.0, 0.0]], bp + [[0, 0], [0, 0.5], [0, 0]]
    s = reward_terms(rp, bp, bv, False, robot_pos_before=before_r, box_pos_before=before_b)
    near = lambda p, b: min(np.hypot(*(b[1:] - p).T))                    # noqa: E731  boxes 1, 2 are open
    approach = np.mean([near(before_r[i], before_b) - near(rp[i], bp) for i in range(2)])
    assert s["shaping_approach"] == pytest.approx(approach) and approach > 0
    assert s["shaping_box"] == pytest.approx(0.5)
    for k in FAITHFUL:
        assert s[k] == t[k]
    with pytest.raises(ValueError, match="box_pos_before"):
        reward_terms(rp, bp, bv, False)
    with pytest.raises(ValueError, match="reward_form"):
        reward_terms(rp, bp, bv, False, shaping=False, reward_form="hover")


def test_reward_terms_in_the_env_sum_to_the_reward_and_honour_scales():
    env = pack(n_robots=2, n_boxes=3, reward_scales={"box_position": 2.0})
    env.reset()
    obs, r, te, tr, info = env.step(np.tile([1.0, 0.2, 0.3], (2, 1)))
    assert set(info["reward_terms"]) == set(DEFAULT_SCALES)
    assert r[0] == pytest.approx(sum(info["reward_terms"].values())) and np.all(r == r[0])
    w = env.world
    d = np.hypot(*w.box_pos.T)
    assert info["reward_terms"]["box_position"] == pytest.approx(2.0 * 0.1 * np.exp(-d * d).sum())
    env2 = pack(n_robots=2, n_boxes=3, shaping=False)
    env2.reset()
    assert set(env2.step(np.zeros((2, 3)))[4]["reward_terms"]) == set(FAITHFUL)


@pytest.mark.parametrize("form", ["paper", "offset", "complete", "potential"])
@pytest.mark.parametrize("shaping", [False, True])
def test_finishing_beats_lingering_for_any_time_left_only_without_the_loophole(form, shaping):
    """Four boxes: three on the site's centre, the last 1.6 m out, two robots holding it there.
    Either the robots push it 0.2 m in (success, the episode ends) or they hover for n decisions
    (boxes still) and time out, or hover and then finish. With time-outs terminal and gamma = 0.99,
    finishing now must beat both for every n up to the 450 decisions of an episode. The paper's
    form pays for hovering: beyond about 4 s left, lingering wins (the loophole)."""
    gamma = 0.99
    rp = np.array([[-2.3, 0.6], [-2.3, -0.6]])                         # 1.2 m apart
    r_in = np.array([[0.0, 0.0], [0.1, 0.4], [0.1, -0.4]])
    b0 = np.vstack([r_in, [[-1.6, 0.0]]])
    b1 = np.vstack([r_in, [[-1.4, 0.0]]])
    still = np.zeros((4, 2))
    kw = dict(reward_form=form, shaping=shaping, robot_pos_before=rp, box_pos_before=b0)
    linger = sum(reward_terms(rp, b0, still, False, decisions_left=449, **kw).values())
    push_v = np.vstack([np.zeros((3, 2)), [[2.0, 0.0]]])
    finish = sum(reward_terms(rp + [0.2, 0.0], b1, push_v, True, decisions_left=449, **kw).values())
    n = np.arange(1, 451)
    linger_n = linger * (1 - gamma ** n) / (1 - gamma)
    later_n = linger * (1 - gamma ** (n - 1)) / (1 - gamma) + gamma ** (n - 1) * finish
    if form in ("offset", "potential"):
        assert linger <= 0 < finish
        assert finish > linger_n.max() and finish >= later_n.max()
    elif form == "complete":   # lingering pays the table's wage, finishing with N left pays more, every N
        assert linger > 0.15

        def finish_at(left):
            return sum(reward_terms(rp + [0.2, 0.0], b1, push_v, True, decisions_left=left, **kw).values())
        for left in (0, 1, 10, 45, 100, 449):
            k = np.arange(1, left + 2)
            assert finish_at(left) > (linger * (1 - gamma ** k) / (1 - gamma)).max()
            assert all(finish_at(left) >= linger * (1 - gamma ** (j - 1)) / (1 - gamma)
                       + gamma ** (j - 1) * finish_at(left - j + 1) for j in (2, 10, left + 1) if j <= left + 1)
    else:
        assert linger > 0.15 and linger_n[-1] > 2 * finish               # the loophole, measured
        first = int(n[np.argmax(linger_n > finish)])
        assert 30 <= first <= 50, first                                 # lingering pays beyond ~4 s left


# ---- observation ------------------------------------------------------------------------
@pytest.mark.parametrize("R,B", [(1, 1), (3, 2), (4, 4)])
def test_observation_shapes_match_declared_dims(R, B):
    env = pack(n_robots=R, n_boxes=B)
    obs = env.reset()
    H = env.H
    assert env.local_dim == 9 and env.entity_dims == {"neighbors": 8 + 2 * H, "boxes": 5 + 2 * H}
    assert env.action_dim == 3 and env.action_low.tolist() == [-2.0, -1.0, -1.5]
    assert obs["local"].shape == (R, 9) and obs["neighbors"].shape == (R, R - 1, 14)
    assert obs["boxes"].shape == (R, B, 11) and obs["boxes_mask"].all() and obs["neighbors_mask"].all()
    assert all(np.isfinite(v).all() for v in obs.values())
    m = pack(n_robots=R, n_boxes=B, local_map="coarse")
    assert m.reset()["local"].shape == (R, 9 + 150) and m.local_dim == 159


def test_box_straight_ahead_appears_at_plus_x_and_frames_of_every_field():
    """Robot 0 at (-5, 0) facing north (yaw pi/2); a box 2 m north of it; robot 1 3 m east."""
    env = pack()
    obs = env.reset_to([[-5.0, 0.0], [-2.0, 0.0]], [math.pi / 2, 0.0], [[-5.0, 2.0]])
    b = obs["boxes"][0, 0]
    np.testing.assert_allclose(b[0:2], [2.0, 0.0], atol=1e-12)                # ahead: +x
    np.testing.assert_allclose(b[2:8], np.tile([2.0, 0.0], 3), atol=1e-12)   # history: it has not moved
    np.testing.assert_allclose(b[8:10], [-2.0, -5.0], atol=1e-12)           # box -> site (5, -2) world
    assert b[10] == 0.0
    np.testing.assert_allclose(obs["local"][0, 6:8], [0.0, -5.0], atol=1e-12)  # site: 5 m east = right
    assert obs["local"][0, 8] == 1.0
    np.testing.assert_allclose(obs["neighbors"][0, 0, 0:2], [0.0, -3.0], atol=1e-12)
    np.testing.assert_allclose(obs["boxes"][1, 0, 0:2], [-3.0, 2.0], atol=1e-12)   # robot 1 faces east
    # a command shows in local and, as the point it leads to in 1 s, in the neighbour's row
    env.reset_to([[-5.0, 0.0], [-2.0, 0.0]], [math.pi / 2, 0.0], [[-5.0, 2.0]])
    obs = env.step(np.array([[5.0, 0.0, 0.0], [1.0, 0.5, 0.2]]))[0]
    np.testing.assert_array_equal(obs["local"][:, 3:6], [[2.0, 0.0, 0.0], [1.0, 0.5, 0.2]])   # clipped
    w = env.world
    aim1 = w.robot_pos[1] + sim.world.body_to_world(np.array([1.0, 0.5]), w.robot_yaw[1])
    np.testing.assert_allclose(obs["neighbors"][0, 0, 12:14],
                               sim.world.world_to_body(aim1 - w.robot_pos[0], w.robot_yaw[0]), atol=1e-12)


def test_box_history_and_in_site_flag():
    env = pack(time_limit_s=20.0)
    env.reset_to([[-3.0, 0.0]], [0.0], [[-2.2, 0.0], [0.5, 0.0]])
    starts = env.world.box_pos.copy()
    for _ in range(5):
        obs = env.step(np.array([[1.0, 0.0, 0.0]]))[0]
    b = obs["boxes"][0]
    assert b[:, 10].tolist() == [0.0, 1.0]
    p, yaw = env.world.robot_pos[0], env.world.robot_yaw[0]
    np.testing.assert_allclose(b[:, 2:4], sim.world.world_to_body(starts - p, yaw), atol=1e-12)  # 5 decisions ago
    assert env.world.box_pos[0, 0] > starts[0, 0]                     # the pushed box moved


def test_comm_radius_masks_far_neighbours():
    env = pack(comm_radius=3.0)
    obs = env.reset_to([[-5.0, 0.0], [-3.0, 0.0], [5.0, 0.0]], [0.0, 0.0, 0.0], [[0.0, 4.0]])
    assert obs["neighbors_mask"][0].tolist() == [True, False]
    assert np.all(obs["neighbors"][0, 1] == 0.0)


# ---- curriculum -------------------------------------------------------------------------
def test_distance_curriculum_moves_up_on_success_down_otherwise_within_bounds():
    env = pack(curriculum=True, curriculum_level=3, time_limit_s=0.1)
    assert env.max_level == 8 and env.spawn_ranges() == ((2.0, 5.0), (1.5, 5.0))
    assert env.spawn_ranges(0) == ((2.0, 2.0), (1.5, 2.0)) and env.spawn_ranges(8) == ((2.0, 10.0), (1.5, 10.0))

    def episode(success):
        boxes = [[0.3, 0.0]] if success else [[-6.0, 0.0]]
        env.reset_to([[4.0, 4.0]], [0.0], boxes)
        played = env.episode_level
        info = env.step(np.zeros((1, 3)))[4]
        assert info["success"] == success and info["level"] == played
        return env.level
    assert episode(True) == 4 and episode(False) == 3 and episode(False) == 2
    env.level = 8
    assert episode(True) == 8
    env.level = 0
    assert episode(False) == 0
    # spawned episodes draw from the level's ranges
    env = pack(curriculum=True, curriculum_level=2, n_robots=4, n_boxes=4)
    for _ in range(10):
        env.reset()
        assert np.hypot(*env.world.robot_pos.T).max() <= 4.0 and np.hypot(*env.world.box_pos.T).max() <= 4.0
    # without the curriculum the level does not move and episodes report nan
    env = pack(time_limit_s=0.1)
    env.reset()
    assert math.isnan(env.step(_zeros(env))[4]["level"]) and env.level == 0


def test_curriculum_level_survives_a_resume():
    venv = sim.make_vec("packing", n_envs=2, seed=3, curriculum=True, time_limit_s=0.3)
    venv.reset()
    for _ in range(7):
        obs, *_, info = venv.step(np.zeros((venv.n_slots, 3)))
        for ep in info["episodes"]:
            assert ep["level"] in range(9) and {"return", "success", "length", "goals_reached",
                                                "n_goals"} <= set(ep)
    venv.envs[0].level, venv.envs[1].level = 5, 2
    state = venv.progress_state()
    fresh = sim.make_vec("packing", n_envs=2, seed=3, curriculum=True, time_limit_s=0.3)
    fresh.restore_progress(state)
    assert [e.level for e in fresh.envs] == [5, 2]
    a, b = venv.reset(), fresh.reset()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


# ---- seeding, batching --------------------------------------------------------------------
def _rollout(env, steps, seed):
    rng = np.random.default_rng(seed)
    out = [env.reset()]
    for _ in range(steps):
        a = rng.uniform(env.action_low, env.action_high, (env.n_agents, 3))
        o, r, te, tr, info = env.step(a)
        out += [o, r, info["reward_terms"]]
        if te[0] or tr[0]:
            out.append(env.reset())
    return out


def test_same_seed_same_trajectory_and_reset_rebuilds():
    a = _rollout(pack(seed=7, n_robots=3, n_boxes=3), 30, 1)
    b = _rollout(pack(seed=7, n_robots=3, n_boxes=3), 30, 1)
    for x, y in zip(a, b):
        if isinstance(x, dict) and "local" not in x:
            assert x == y
        elif isinstance(x, dict):
            for k in x:
                np.testing.assert_array_equal(x[k], y[k])
        else:
            np.testing.assert_array_equal(x, y)
    env = pack(seed=7)
    o1 = env.reset(seed=11)
    env.step(_zeros(env))
    o2 = env.reset(seed=11)
    for k in o1:
        np.testing.assert_array_equal(o1[k], o2[k])


@pytest.mark.parametrize("fixed_entity_pad", [False, True])
def test_vec_batched_step_equals_per_env_step(fixed_entity_pad):
    """sim.VecEnv steps PackingEnvs in one pass (step_batch / observe_batch); the outputs equal
    those of each env stepped alone and padded into the slots, bit for bit, through auto-resets."""
    kw = dict(n_robots=(1, 4), n_boxes=(1, 4), time_limit_s=1.5, curriculum=True, record=False)
    venv = sim.make_vec("packing", n_envs=4, seed=5, fixed_entity_pad=fixed_entity_pad, **kw)
    assert venv._observe_batch is not None
    singles = [PackingEnv(seed=np.random.SeedSequence([5, e]), **kw) for e in range(4)]
    ended, obs = assert_batched_equals_single(venv, singles, ("neighbors", "boxes"), 40, np.random.default_rng(0))
    if fixed_entity_pad:
        assert obs["neighbors"].shape[1] >= venv.max_agents - 1 and obs["boxes"].shape[1] >= 4
    assert ended >= 4


# ---- errors -------------------------------------------------------------------------------
@pytest.mark.parametrize("opts,name", [
    (dict(n_robots=0), "n_robots"), (dict(n_boxes=(3, 2)), "n_boxes"), (dict(n_boxes=11), "n_boxes"),
    (dict(robot_distance=(2.0, 12.0)), "robot_distance"), (dict(box_distance=(1.0, 5.0)), "box_distance"),
    (dict(robot_distance=5.0), "robot_distance"), (dict(time_limit_s=0), "time_limit_s"),
    (dict(local_map="huge"), "local_map"), (dict(reward_form="hover"), "reward_form"),
    (dict(reward_scales={"distance": 1.0}), "reward_scales"), (dict(curriculum_level=9), "curriculum_level"),
    (dict(site_radius=-1.0), "site_radius"), (dict(history_stride=0), "history_stride"),
    (dict(comm_radius=-2.0), "comm_radius"), (dict(n_box=2), "unknown option"),
])
def test_bad_options_raise_value_error_naming_the_argument(opts, name):
    with pytest.raises(ValueError, match=name):
        sim.make("packing", **opts)


def test_bad_actions_raise_and_env_and_batch_stay_usable():
    env = pack(n_robots=2, n_boxes=2)
    with pytest.raises(ValueError, match="reset"):
        env.step(np.zeros((2, 3)))
    env.reset()
    before = env.world.robot_pos.copy()
    for bad in (np.zeros((2, 2)), np.zeros((3, 3)), np.array([[0.0, np.nan, 0.0], [0, 0, 0]])):
        with pytest.raises(ValueError, match="actions"):
            env.step(bad)
    np.testing.assert_array_equal(env.world.robot_pos, before)
    assert env.steps == 0
    env.step(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="box_pos"):
        env.reset_to([[3.0, 0.0]], [0.0], np.zeros((0, 2)))
    with pytest.raises(ValueError, match="robot_yaw"):
        env.reset_to([[3.0, 0.0]], [0.0, 1.0], [[5.0, 0.0]])
    venv = sim.make_vec("packing", n_envs=2, seed=0, n_robots=2)
    obs = venv.reset()
    a = np.zeros((venv.n_slots, 3))
    a[venv.max_agents] = np.inf                                       # env 1's first robot
    state = [e.world.robot_pos.copy() for e in venv.envs]
    with pytest.raises(ValueError, match="env 1"):
        venv.step(a)
    for e, s in zip(venv.envs, state):
        np.testing.assert_array_equal(e.world.robot_pos, s)
    venv.step(np.zeros((venv.n_slots, 3)))


def test_observe_batch_of_one_env_is_its_observation():
    env = pack(n_robots=3, n_boxes=2, seed=4)
    env.reset()
    env.step(np.tile([1.0, 0.0, 0.5], (3, 1)))
    ob = observe_batch([env], 5, 6, 4)                               # padded to 5 slots, 6 neighbours, 4 boxes
    own = env._obs()
    np.testing.assert_array_equal(ob["local"][:3], own["local"])
    np.testing.assert_array_equal(ob["boxes"][:3, :2], own["boxes"])
    assert not ob["local"][3:].any() and not ob["boxes_mask"][:, 2:].any() and ob["agent_mask"].sum() == 3


# ---- training smoke run -------------------------------------------------------------------
def test_two_iteration_training_run_on_packing(tmp_path):
    from rl import PPOConfig, train
    venv = sim.make_vec("packing", n_envs=2, seed=0, n_robots=(1, 2), n_boxes=(1, 2), time_limit_s=1.0,
                        curriculum=True)
    cfg = PPOConfig(num_steps_per_env=8, num_learning_epochs=1, num_mini_batches=2)
    net = dict(encoder_hidden=(8,), encoder_out=4, policy_hidden=(16,), value_hidden=(16,))
    out = train(venv, tmp_path, iterations=2, config=cfg, network=net, seed=0, verbose=False, plot=False)
    assert (tmp_path / "policy.npz").exists() and (tmp_path / "progress.csv").exists()
    rows = (tmp_path / "progress.csv").read_text().splitlines()
    assert len(rows) == 3 and isinstance(out, dict)


def test_render_figure_and_gif(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    env = pack(n_robots=2, n_boxes=2, time_limit_s=0.3)
    env.reset()
    for _ in range(3):
        env.step(np.zeros((2, 3)))
    assert env.render() is not None
    assert env.render(tmp_path / "ep.gif").exists()


def test_potential_form_pays_each_boxs_pull_once_on_a_constructed_move():
    """reward_form='potential': a box pushed from 2 m to 1 m (entering the 1.5 m site) pays
    box_position 0.5 (gamma e^-1 - e^-4) and progress 0.25 (gamma * 1 - 0) once; standing still
    afterwards pays (gamma - 1) Phi <= 0, and box_velocity stays the table's."""
    g, rp = 0.99, np.array([[-3.0, 0.0]])
    b0, b1, v = np.array([[-2.0, 0.0]]), np.array([[-1.0, 0.0]]), np.array([[1.0, 0.0]])
    t = reward_terms(rp, b1, v, True, shaping=False, reward_form="potential", box_pos_before=b0, gamma=g)
    assert t["box_position"] == pytest.approx(0.5 * (g * math.exp(-1) - math.exp(-4)))
    assert t["progress"] == pytest.approx(0.25 * g)
    assert t["box_velocity"] == pytest.approx(0.1 * 0.1 * 1.0)
    still = reward_terms(rp, b1, np.zeros((1, 2)), False, shaping=False, reward_form="potential",
                         box_pos_before=b1, gamma=g)
    assert still["box_position"] == pytest.approx(0.5 * (g - 1) * math.exp(-1)) and still["progress"] < 0
    with pytest.raises(ValueError, match="box_pos_before"):
        reward_terms(rp, b1, v, False, shaping=False, reward_form="potential")
