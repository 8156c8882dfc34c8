"""sim navigation task, sim.make / sim.make_vec protocol, curriculum and the scripted baseline."""

import math
import warnings

import numpy as np
import pytest
from sim_reference import reference_distance, reference_greedy_matching, reference_observation, reference_step

import sim
import sim.navigation as nav_module
import sim.navigation_reward as nav_reward
from rl import PPOConfig, train
from sim.baseline import GreedyBaseline, run_episode
from sim.geodesic import GeodesicField, distances
from sim.navigation import (DEFAULT_SCALES, SHAPING_INFLATE, NavigationEnv, goal_touch_distance, greedy_matching,
                            observe_batch, reward_terms, step_batch)
from sim.terrains import CURRICULUM
from sim.world import World, world_to_body


def nav(**kw):
    kw.setdefault("seed", 0)
    return sim.make("navigation", **kw)


# ---- make / options ---------------------------------------------------------------
def test_make_rejects_unknown_tasks_and_options():
    assert all(cls is not None for cls in sim.TASKS.values())          # every task is implemented
    with pytest.raises(ValueError, match="unknown task 'golf'"):
        sim.make("golf")
    with pytest.raises(ValueError, match="unknown option.*'n_robot'"):
        sim.make("navigation", n_robot=3)
    with pytest.raises(ValueError, match="terrain"):
        sim.make("navigation", terrain="moon")
    with pytest.raises(ValueError, match="n_robots"):
        sim.make("navigation", n_robots=0)
    with pytest.raises(ValueError, match="local_map"):
        sim.make("navigation", local_map="huge")
    for bad in (-1.0, 0.0, float("nan")):
        with pytest.raises(ValueError, match="comm_radius"):
            sim.make("navigation", comm_radius=bad)
    with pytest.raises(ValueError, match="unknown option"):
        sim.make_vec("navigation", 2, bogus=1)


@pytest.mark.parametrize("terrain", sim.TERRAINS + ("curriculum",))
def test_every_terrain_builds_and_steps(terrain):
    env = nav(terrain=terrain, n_robots=4, n_goals=3)
    obs = env.reset()
    assert obs["local"].shape == (4, env.local_dim)
    o, r, te, tr, info = env.step(np.zeros((4, 2)))
    assert r.shape == te.shape == tr.shape == (4,)
    # goals are in free space, robots spawn clear of walls
    assert not env.world.occupied(env.goals).any()
    assert not env.world.occupied(env.world.robot_pos).any()


def test_goals_are_15_to_30_m_from_the_centroid_on_training_terrains():
    for terrain in ("open", "obstacles", "rooms"):
        env = nav(terrain=terrain)
        for s in range(3):
            env.reset(seed=s)
            d = np.hypot(*(env.goals - env.world.robot_pos.mean(0)).T)
            assert np.all((d >= 15.0 - 1e-9) & (d <= 30.0 + 1e-9))


# ---- observations --------------------------------------------------------------------
@pytest.mark.parametrize("R,G", [(1, 1), (2, 3), (4, 4)])
def test_observation_shapes_match_declared_dims(R, G):
    env = nav(n_robots=R, n_goals=G)
    obs = env.reset()
    assert obs["local"].shape == (R, env.local_dim) == (R, 156)
    assert obs["neighbors"].shape == (R, R - 1, env.entity_dims["neighbors"])
    assert obs["neighbors_mask"].shape == (R, R - 1) and obs["neighbors_mask"].all()
    assert obs["goals"].shape == (R, G, env.entity_dims["goals"])
    assert obs["goals_mask"].dtype == bool and obs["goals_mask"].all()
    assert list(env.entity_dims) == ["neighbors", "goals"] and env.action_dim == 2
    assert sim.make("navigation", local_map="full").local_dim == 6 + 29 * 19
    assert sim.make("navigation", local_map="none").local_dim == 6


def test_neighbour_straight_ahead_appears_at_plus_x_and_goals_in_body_frame():
    env = nav(n_robots=2, n_goals=1)
    # robot 0 at origin facing +y; robot 1 3 m north of it, facing -x; goal 5 m west of robot 0
    obs = env.reset_to([[0.0, 0.0], [0.0, 3.0]], [np.pi / 2, np.pi], [[-5.0, 0.0]])
    n0 = obs["neighbors"][0, 0]
    assert np.allclose(n0[0:2], [3.0, 0.0], atol=1e-12)                 # straight ahead: +x
    assert np.allclose(n0[2:4], [math.cos(np.pi / 2), math.sin(np.pi / 2)], atol=1e-12)
    n1 = obs["neighbors"][1, 0]                                          # robot 0 seen by robot 1
    assert np.allclose(n1[0:2], [0.0, 3.0], atol=1e-12)                  # facing -x: south is its left
    g0 = obs["goals"][0, 0]
    assert np.allclose(g0, [0.0, 5.0, 5.0, 0.0, 1.0, 0.0], atol=1e-12)    # west = left of a north-facing robot


def test_neighbour_velocity_history_and_short_goal():
    env = nav(n_robots=2, n_goals=1, history_steps=2, history_stride=1)
    env.reset_to([[0.0, 0.0], [4.0, 0.0]], [0.0, 0.0], [[20.0, 10.0]])
    p1_start = env.world.robot_pos[1].copy()
    env.step(np.array([[0.0, 0.0], [2.0, 0.0]]))
    p1_after1 = env.world.robot_pos[1].copy()
    obs, *_ = env.step(np.array([[0.0, 0.0], [2.0, 0.0]]))
    w = env.world
    n = obs["neighbors"][0, 0]
    assert env.entity_dims["neighbors"] == 8 + 2 * 2 == len(n)
    assert np.allclose(n[4:6], world_to_body(w.robot_vel[1] - w.robot_vel[0], w.robot_yaw[0]))
    assert n[4] > 0.5                                                   # moving away along +x
    assert np.allclose(n[6:8], world_to_body(p1_after1 - w.robot_pos[0], w.robot_yaw[0]))
    assert np.allclose(n[8:10], world_to_body(p1_start - w.robot_pos[0], w.robot_yaw[0]))
    assert np.allclose(n[10:12], world_to_body(env.short_goal_w[1] - w.robot_pos[0], w.robot_yaw[0]))
    assert np.allclose(obs["local"][0, 3:5], world_to_body(env.short_goal_w[0] - w.robot_pos[0], w.robot_yaw[0]))


def test_comm_radius_masks_far_neighbours():
    env = nav(n_robots=3, n_goals=1, comm_radius=5.0)
    obs = env.reset_to([[0, 0], [3, 0], [10, 0]], [0, 0, 0], [[20, 0]])
    assert obs["neighbors_mask"][0].tolist() == [True, False]
    assert np.all(obs["neighbors"][0, 1] == 0)


def test_local_map_in_observation_sees_a_wall_ahead():
    env = nav(n_robots=1, n_goals=1, local_map="full")
    obs = env.reset_to([[0.0, 0.0]], [0.0], [[20.0, 0.0]], walls=[(1.0, -5.0, 1.6, 5.0)])
    m = obs["local"][0, 6:].reshape(29, 19)
    assert m[21:25].all() and not m[:21].any() and not m[25:].any()


# ---- goals, termination ---------------------------------------------------------------------
def test_goal_reached_when_any_robot_touches_it_and_success_when_all_are():
    env = nav(n_robots=2, n_goals=2)
    # goal 0 0.89 m ahead of robot 0's centre (front face at 0.4 m, disk radius 0.5): touching
    obs = env.reset_to([[0, 0], [0, 5]], [0, 0], [[0.89, 0.0], [0.0, 10.0]])
    assert env.reached.tolist() == [True, False]
    assert obs["goals"][:, 0, 5].tolist() == [1.0, 1.0] and obs["goals"][:, 1, 5].tolist() == [0.0, 0.0]
    assert obs["goals_mask"].all()                                       # a reached goal stays an entity
    env2 = nav(n_robots=1, n_goals=1)
    env2.reset_to([[0, 0]], [0], [[0.95, 0.0]])
    assert not env2.reached[0]                                           # 0.05 m short of touching
    # robot 1 drives north to goal 1 -> success, terminated, termination reward
    for k in range(60):
        a = np.zeros((2, 2))
        a[1] = world_to_body(env.goals[1] - env.world.robot_pos[1], env.world.robot_yaw[1])
        obs, r, te, tr, info = env.step(a * min(1.0, 2.0 / np.hypot(*a[1])))
        if te[0]:
            break
    env_rot = env.world.robot_yaw[1]
    assert te.all() and not tr.any() and info["success"] and info["goals_reached"] == 2
    assert info["reward_terms"]["termination"] == DEFAULT_SCALES["termination"]
    assert info["completion_time_s"] == pytest.approx(env.steps * 0.1)
    assert abs(env_rot) > 0.5                                            # it turned towards the goal
    with pytest.raises(ValueError, match="reset"):
        env.step(np.zeros((2, 2)))


def test_time_limit_truncates_at_45_s():
    env = nav(n_robots=1, n_goals=1)
    assert env.max_steps == 450
    env = nav(n_robots=1, n_goals=1, time_limit_s=1.0)
    env.reset()
    for k in range(10):
        obs, r, te, tr, info = env.step(np.zeros((1, 2)))
    assert tr[0] and not te[0] and not info["success"] and math.isnan(info["completion_time_s"])


# ---- rewards, term by term ----------------------------------------------------------------------
def test_reward_terms_on_constructed_situations():
    dt = 0.1
    pos = np.array([[0.0, 0.0], [0.8, 0.0], [10.0, 0.0]])
    vel = np.array([[0.5, 0.0], [3.0, 0.0], [0.0, 0.0]])
    goals = np.array([[0.0, 1.0], [30.0, 0.0], [10.0, 0.3]])
    before = np.array([False, False, False])
    now = np.array([False, False, True])
    collided = np.array([True, False, False])
    t = reward_terms(pos, vel, goals, before, now, collided, success=False, dt=dt, reward_form="paper",
                     robot_pos_before=pos - np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 1.0]]))
    assert t["termination"] == 0.0
    # unreached goals: goal 0 at 1 m from robot 0, goal 1 at 20 m from robot 2 (exp(-400) ~ 0); goal 2 reached
    assert t["distance"] == pytest.approx(5.0 * dt * (math.exp(-1.0) + math.exp(-400.0)))
    assert t["motion"] == pytest.approx(1.0 * dt * (0.5 + 1.0 + 0.0) / 3)      # clip(speed, 0, 1)
    assert t["neighbor"] == pytest.approx(-1.0 * dt * 2 / 3)                # robots 0 and 1 are 0.8 m apart
    assert t["collision"] == pytest.approx(-2.0 * dt * 1 / 3)
    assert t["shaping_goal"] == 1.0                                          # goal 2 newly reached
    # progress: Phi(s') - Phi(s), Phi = -sum of unreached goals' nearest-robot distances; robot 2 moved
    # 1 m north: before, goal 1 was hypot(20, 1) and goal 2 (then unreached) 1.3 m from it
    d_before = 1.0 + math.hypot(20.0, 1.0) + 1.3
    d_after = 1.0 + 20.0
    assert t["shaping_progress"] == pytest.approx(d_before - d_after)
    t2 = reward_terms(pos, vel, goals, now, np.ones(3, bool), np.zeros(3, bool), success=True, dt=dt,
                      shaping=False, reward_form="paper")
    assert t2["termination"] == 10.0 and t2["distance"] == 0.0 and t2["collision"] == 0.0
    assert "shaping_progress" not in t2                                      # faithful reward only
    t3 = reward_terms(pos[:1], vel[:1], goals, before, before, np.zeros(1, bool), False, dt=dt,
                      scales={"distance": 0.0}, shaping=False, reward_form="paper")
    assert t3["neighbor"] == 0.0 and t3["distance"] == 0.0                    # one robot: no neighbours


def test_potential_reward_terms_on_a_constructed_situation():
    """reward_form='potential': distance = gamma Phi(s') - Phi(s) with reached goals counting 1,
    motion = mean clip(|v|, 0, 1) - 1; the other terms as in the paper's form."""
    dt, g = 0.1, 0.95
    before_pos = np.array([[0.0, 0.0], [5.0, 0.0]])
    pos = np.array([[0.0, 0.5], [5.0, 0.0]])                  # robot 0 moved 0.5 m towards goal 0
    vel = np.array([[0.5, 0.0], [2.0, 0.0]])
    goals = np.array([[0.0, 2.0], [5.0, 0.3]])                # goal 1 is touched by robot 1 now
    r0, r1 = np.array([False, False]), np.array([False, True])
    t = reward_terms(pos, vel, goals, r0, r1, np.zeros(2, bool), success=False, dt=dt, gamma=g,
                     robot_pos_before=before_pos, reward_form="potential")
    phi0 = math.exp(-4.0) + math.exp(-0.09)
    phi1 = math.exp(-1.5 ** 2) + 1.0
    assert t["distance"] == pytest.approx(5.0 * (g * phi1 - phi0))
    assert t["motion"] == pytest.approx(1.0 * dt * ((0.5 + 1.0) / 2 - 1.0))
    paper = reward_terms(pos, vel, goals, r0, r1, np.zeros(2, bool), success=False, dt=dt,
                         robot_pos_before=before_pos, reward_form="paper")
    for k in ("termination", "neighbor", "collision", "shaping_progress", "shaping_goal"):
        assert t[k] == paper[k]
    off = reward_terms(pos, vel, goals, r0, r1, np.zeros(2, bool), success=False, dt=dt,
                       robot_pos_before=before_pos, reward_form="offset")
    assert off["distance"] == pytest.approx(5.0 * dt * (math.exp(-1.5 ** 2) - 1.0))   # goal 1 reached now
    assert off["motion"] == pytest.approx(paper["motion"] - 1.0 * dt)
    for k in ("termination", "neighbor", "collision", "shaping_progress", "shaping_goal"):
        assert off[k] == paper[k]
    with pytest.raises(ValueError, match="reward_form"):
        reward_terms(pos, vel, goals, r0, r1, np.zeros(2, bool), False, reward_form="hover",
                     robot_pos_before=before_pos)
    with pytest.raises(ValueError, match="reward_form"):
        nav(reward_form="nope")
    with pytest.raises(ValueError, match="reward_gamma"):
        nav(reward_gamma=0.0)


@pytest.mark.parametrize("form", ["potential", "offset", "paper", "complete"])
def test_finishing_beats_lingering_for_any_time_left_only_without_the_loophole(form):
    """One robot circles 0.85 m from the last open goal at 1 m/s (without touching it: its
    0.25 m half-width leaves 0.6 m > the 0.5 m goal radius) until the time limit, or touches
    the goal now and ends the episode. With time-outs terminal and gamma = 0.99, touching now
    must be worth more than circling for n decisions, for every n up to the 450 of an
    episode, and more than circling first and touching it later. The paper's form pays for
    circling: beyond about 4 s left, lingering wins there (the loophole this form fixes)."""
    gamma, dt, d = 0.99, 0.1, 0.85
    goals = np.array([[0.0, 0.0], [20.0, 0.0]])                        # goal 1 reached earlier
    reached = np.array([False, True])

    def terms(p0, p1, v, now_reached, success, left=450):
        return sum(reward_terms(np.array([p1]), np.array([v]), goals, reached, now_reached,
                                np.zeros(1, bool), success, dt=dt, robot_pos_before=np.array([p0]),
                                reward_form=form, gamma=gamma, decisions_left=left).values())
    a0, a1 = 0.0, 1.0 * dt / d                                         # 0.1 m along the circle
    circle = lambda a: np.array([d * math.cos(a), d * math.sin(a)])      # noqa: E731
    tangent = np.array([-math.sin(a1), math.cos(a1)])
    assert goal_touch_distance(circle(a1)[None], np.array([a1 + math.pi / 2]), goals[:1])[0, 0] > 0.5
    linger = terms(circle(a0), circle(a1), tangent, reached, False)
    finish = terms(circle(a0), 0.7 * circle(a0) / d, np.array([-1.0, 0.0]), np.array([True, True]), True)
    n = np.arange(1, 451)
    linger_n = linger * (1 - gamma ** n) / (1 - gamma)                  # circle n decisions, time out
    later_n = linger * (1 - gamma ** (n - 1)) / (1 - gamma) + gamma ** (n - 1) * finish
    if form in ("potential", "offset"):
        assert linger < 0 < finish
        assert finish > linger_n.max() and finish >= later_n.max()
    elif form == "complete":   # lingering pays, but finishing with N decisions left pays more, for every N
        assert linger > 0.3
        for left in (0, 1, 10, 45, 100, 449):
            now = terms(circle(a0), 0.7 * circle(a0) / d, np.array([-1.0, 0.0]), np.array([True, True]), True, left)
            k = np.arange(1, left + 2)                 # linger k decisions (the last one times out)
            assert now > (linger * (1 - gamma ** k) / (1 - gamma)).max()
            later = [linger * (1 - gamma ** (j - 1)) / (1 - gamma) + gamma ** (j - 1) * terms(
                circle(a0), 0.7 * circle(a0) / d, np.array([-1.0, 0.0]), np.array([True, True]), True,
                left - j + 1) for j in (2, 10, left + 1) if j <= left + 1]
            assert all(now >= x for x in later)
    else:
        assert linger > 0.3 and linger_n[-1] > 2 * finish               # the loophole, measured
        first = int(n[np.argmax(linger_n > finish)])
        assert 30 <= first <= 50, first                                 # lingering pays beyond ~4 s left


def test_capped_reward_pays_the_tables_wage_up_to_its_budget_and_the_rest_on_touching():
    """reward_form='capped': each open goal pays min(dt exp(-d^2), cap - paid), the decision that
    reaches it pays cap - paid, a goal reached earlier nothing; ``distance_paid`` (G,) s is updated
    in place; every other term is the paper form's."""
    dt, cap = 0.1, 0.25
    before_pos = np.array([[0.0, 0.0], [5.0, 0.0]])
    pos = np.array([[0.0, 0.5], [5.0, 0.0]])
    vel = np.array([[0.5, 0.0], [2.0, 0.0]])
    goals = np.array([[0.0, 1.0], [5.0, 0.3], [9.0, 9.0]])     # goal 1 touched now, goal 2 reached earlier
    r0, r1 = np.array([False, False, True]), np.array([False, True, True])
    paid = np.array([0.2, 0.05, 0.0])
    kw = dict(success=False, dt=dt, robot_pos_before=before_pos, distance_cap_s=cap)
    t = reward_terms(pos, vel, goals, r0, r1, np.zeros(2, bool), reward_form="capped", distance_paid=paid, **kw)
    wage0 = dt * math.exp(-0.25)                                # 0.5 m from goal 0: 0.0779 > the 0.05 left
    assert t["distance"] == pytest.approx(5.0 * ((cap - 0.2) + (cap - 0.05)))
    np.testing.assert_allclose(paid, [cap, cap, 0.0])           # both budgets spent, in place
    assert wage0 > cap - 0.2
    paper = reward_terms(pos, vel, goals, r0, r1, np.zeros(2, bool), reward_form="paper", **kw)
    for k in ("termination", "motion", "neighbor", "collision", "shaping_progress", "shaping_goal"):
        assert t[k] == paper[k]
    # with budget left, an open goal pays the table's wage exactly
    fresh = np.zeros(3)
    t = reward_terms(pos, vel, goals, r0, r0, np.zeros(2, bool), reward_form="capped", distance_paid=fresh, **kw)
    paper = reward_terms(pos, vel, goals, r0, r0, np.zeros(2, bool), reward_form="paper", **kw)
    assert t["distance"] == pytest.approx(paper["distance"]) and fresh[0] == pytest.approx(wage0)
    with pytest.raises(ValueError, match="distance_paid"):
        reward_terms(pos, vel, goals, r0, r1, np.zeros(2, bool), reward_form="capped", **kw)
    with pytest.raises(ValueError, match="distance_cap_s"):
        nav(reward_form="capped", distance_cap_s=0.0)


def test_capped_reward_finishing_beats_lingering_for_any_time_left():
    """The situation of the test above (one robot circling 0.85 m from the last open goal at
    1 m/s), played decision by decision because the capped form remembers what each goal has
    paid: touching now beats circling n decisions and timing out, and circling n decisions
    and then touching, for every n up to the 450 of an episode (time-outs terminal)."""
    gamma, dt, d = 0.99, 0.1, 0.85
    goals, reached = np.array([[0.0, 0.0], [20.0, 0.0]]), np.array([False, True])
    step = 1.0 * dt / d
    circle = lambda a: np.array([d * math.cos(a), d * math.sin(a)])      # noqa: E731

    def reward(a0, touch, paid):
        a1 = a0 + step
        p1, v = ((0.7 * circle(a0) / d, np.array([-1.0, 0.0])) if touch
                 else (circle(a1), np.array([-math.sin(a1), math.cos(a1)])))
        now = np.array([True, True]) if touch else reached
        return sum(reward_terms(np.array([p1]), np.array([v]), goals, reached, now, np.zeros(1, bool), touch,
                                dt=dt, robot_pos_before=np.array([circle(a0)]), reward_form="capped",
                                gamma=gamma, distance_paid=paid).values())
    finish_now = reward(0.0, True, np.zeros(2))
    paid, linger, best_later = np.zeros(2), 0.0, -np.inf
    for n in range(1, 451):
        best_later = max(best_later, linger + gamma ** (n - 1) * reward((n - 1) * step, True, paid.copy()))
        linger += gamma ** (n - 1) * reward((n - 1) * step, False, paid)
        assert finish_now > linger, n
    assert finish_now >= best_later
    assert paid[0] == pytest.approx(1.0)           # the budget (1 s) ran out while circling, then paid nothing
    assert finish_now > 10.0 + 5.0                 # termination + the whole budget at once


def test_capped_reward_pays_each_reached_goal_its_budget_exactly_alone_and_in_a_batch():
    """Episodes in the capped form: a reached goal has paid 5 x cap in all, and step_batch of two
    envs with different goal counts (padded) gives each the rewards it gets stepped alone."""
    def make(goals):
        env = nav(reward_form="capped", distance_cap_s=0.5, n_robots=1, n_goals=(1, 4))
        env.reset_to([[0.0, 0.0]], [0.0], goals)
        return env
    layouts = ([[1.5, 0.0], [3.0, 0.5]], [[2.0, 0.0]])
    alone, batch = [make(g) for g in layouts], [make(g) for g in layouts]
    forward = [np.array([[1.0, 0.0]]) for _ in layouts]
    pay_alone, pay_batch = [[], []], [[], []]
    while not all(e.done for e in alone):
        live = [k for k, e in enumerate(alone) if not e.done]
        for k in live:
            _, r, _, _, info = alone[k].step(forward[k])
            pay_alone[k].append((r[0], info["reward_terms"]["distance"]))
        r, _, _, terms = step_batch([batch[k] for k in live], [forward[k] for k in live])
        for i, k in enumerate(live):
            pay_batch[k].append((r[i], terms["distance"][i]))
    assert pay_alone == pay_batch                                   # bit for bit
    for env, pays, g in zip(alone, pay_alone, layouts):
        assert env.reached.all()
        assert sum(p[1] for p in pays) == pytest.approx(5.0 * 0.5 * len(g), abs=1e-12)
        np.testing.assert_allclose(env.distance_paid, 0.5)


@pytest.mark.parametrize("form", ["potential", "paper"])
def test_time_term_is_off_by_default_and_charges_every_decision(form):
    """``time`` (scale per second, default 0): absent from the terms unless scaled; scaled -1, it costs
    0.1 per decision, so the same route driven 2 s slower is worth 2 less even undiscounted."""
    pos0, pos1, vel = np.array([[0.0, 0.0]]), np.array([[0.2, 0.0]]), np.array([[2.0, 0.0]])
    goals, r = np.array([[10.0, 0.0]]), np.array([False])
    kw = dict(dt=0.1, robot_pos_before=pos0, reward_form=form, gamma=1.0)
    plain = reward_terms(pos1, vel, goals, r, r, np.zeros(1, bool), False, **kw)
    assert "time" not in plain and DEFAULT_SCALES["time"] == 0.0
    timed = reward_terms(pos1, vel, goals, r, r, np.zeros(1, bool), False, scales={"time": -1.0}, **kw)
    assert timed["time"] == pytest.approx(-0.1) and all(timed[k] == plain[k] for k in plain)
    assert sum(timed.values()) == pytest.approx(sum(plain.values()) - 0.1)
    # 20 decisions more of the same episode: 20 x 0.1 = 2 more cost, whatever else pays
    assert 20 * (sum(timed.values()) - sum(plain.values())) == pytest.approx(-2.0)
    env = nav(reward_scales={"time": -2.0}, n_robots=1, n_goals=1)
    env.reset()
    _, _, _, _, info = env.step(np.zeros((1, env.action_dim)))
    assert info["reward_terms"]["time"] == pytest.approx(-0.2)


def test_progress_shaping_targets_on_a_constructed_situation():
    """One robot between two goals 10 m east and west: under 'goals' the potential has a
    stationary point there (moving east 1 m: -1 + 1 = 0); 'nearest' and 'matching' pay the
    progress towards one goal."""
    goals = np.array([[10.0, 0.0], [-10.0, 0.0]])
    before, after = np.array([[0.2, 0.0]]), np.array([[1.2, 0.0]])
    kw = dict(robot_vel=np.zeros((1, 2)), goals=goals, reached_before=np.zeros(2, bool),
              reached_now=np.zeros(2, bool), collided=np.zeros(1, bool), success=False,
              robot_pos_before=before)
    assert reward_terms(after, shaping_target="goals", **kw)["shaping_progress"] == pytest.approx(0.0)
    for target in ("nearest", "matching"):
        assert reward_terms(after, shaping_target=target, **kw)["shaping_progress"] == pytest.approx(1.0)
    # two robots, two goals: robot 0 is nearest to both goals, robot 1 a little farther from goal 1.
    # 'nearest' sends both to goal 0; 'matching' pairs robot 0-goal 0, then robot 1-goal 1.
    goals = np.array([[5.0, 0.0], [0.0, 6.0]])
    before = np.array([[0.0, 0.0], [0.0, -1.0]])
    after = before + np.array([[1.0, 0.0], [0.0, 1.0]])          # robot 0 east, robot 1 north
    kw.update(goals=goals, robot_pos_before=before, robot_vel=np.zeros((2, 2)), collided=np.zeros(2, bool))
    d = lambda p, g: float(np.hypot(*(goals[g] - p)))          # noqa: E731
    near = ((d(before[0], 0) - d(after[0], 0)) + (d(before[1], 0) - d(after[1], 0))) / 2
    match = ((d(before[0], 0) - d(after[0], 0)) + (d(before[1], 1) - d(after[1], 1))) / 2
    assert reward_terms(after, shaping_target="nearest", **kw)["shaping_progress"] == pytest.approx(near)
    assert reward_terms(after, shaping_target="matching", **kw)["shaping_progress"] == pytest.approx(match)
    # a goal reached in the decision still counts as the target it was before
    kw.update(reached_now=np.array([True, False]))
    assert reward_terms(after, shaping_target="matching", **kw)["shaping_progress"] == pytest.approx(match)
    with pytest.raises(ValueError, match="shaping_target"):
        reward_terms(after, shaping_target="nope", **kw)
    with pytest.raises(ValueError, match="shaping_target"):
        nav(shaping_target="nope")


def test_held_matching_keeps_each_robot_its_goal_until_that_goal_is_reached():
    """Goals (5, 0) and (0, 6); robots at (0, 0) and (0, -1): the greedy matching pairs robot 0 with
    goal 0 (5 m, the closest pair) and robot 1 with goal 1. After robot 0 drives 2 m north and
    robot 1 1 m east, the per-decision matching swaps them (robot 0 is 4 m from goal 1); the held
    one keeps them until goal 0 is reached, then rematches (both to the open goal 1)."""
    goals = np.array([[5.0, 0.0], [0.0, 6.0]])
    d = lambda p, g: float(np.hypot(*(goals[g] - p)))          # noqa: E731
    p0, p1, p2 = (np.array([[0.0, 0.0], [0.0, -1.0]]), np.array([[0.0, 2.0], [1.0, -1.0]]),
                  np.array([[0.0, 3.0], [2.0, -1.0]]))
    kw = dict(robot_vel=np.zeros((2, 2)), goals=goals, collided=np.zeros(2, bool), success=False,
              shaping_credit="own", reached_before=np.zeros(2, bool), reached_now=np.zeros(2, bool))
    held = np.full(2, -1, dtype=np.intp)
    t = reward_terms(p1, robot_pos_before=p0, shaping_target="matching_held", held_matching=held, **kw)
    np.testing.assert_array_equal(held, [0, 1])
    np.testing.assert_allclose(t["shaping_progress"], [d(p0[0], 0) - d(p1[0], 0), d(p0[1], 1) - d(p1[1], 1)])
    t = reward_terms(p2, robot_pos_before=p1, shaping_target="matching_held", held_matching=held, **kw)
    np.testing.assert_array_equal(held, [0, 1])                                  # held: the same pairs
    np.testing.assert_allclose(t["shaping_progress"], [d(p1[0], 0) - d(p2[0], 0), d(p1[1], 1) - d(p2[1], 1)])
    swapped = reward_terms(p2, robot_pos_before=p1, shaping_target="matching", **kw)["shaping_progress"]
    np.testing.assert_allclose(swapped, [d(p1[0], 1) - d(p2[0], 1), d(p1[1], 0) - d(p2[1], 0)])
    kw.update(reached_before=np.array([True, False]), reached_now=np.array([True, False]))
    t = reward_terms(p1, robot_pos_before=p2, shaping_target="matching_held", held_matching=held, **kw)
    np.testing.assert_array_equal(held, [1, 1])                                  # goal 0 closed: rematched
    np.testing.assert_allclose(t["shaping_progress"], [d(p2[0], 1) - d(p1[0], 1), d(p2[1], 1) - d(p1[1], 1)])
    with pytest.raises(ValueError, match="held_matching is required"):
        reward_terms(p1, robot_pos_before=p2, shaping_target="matching_held", **kw)
    # in an env: the held goals are reset to -1 per episode and then name open goals
    env = nav(n_robots=3, n_goals=2, shaping_target="matching_held", shaping_credit="own", seed=2, record=False)
    env.reset()
    np.testing.assert_array_equal(env.held_matching, [-1, -1, -1])
    env.step(np.zeros((3, env.action_dim)))
    assert env.held_matching.shape == (3,) and set(env.held_matching) <= {0, 1}


def test_own_shaping_credit_pays_each_robot_its_own_progress_and_keeps_the_team_mean():
    """Robot 0 drives 1 m straight at goal 0, robot 1 stands: with the own credit robot 0 gets 1
    and robot 1 nothing; the team credit pays both the mean, 0.5. In a whole env the rewards
    then differ between robots, their mean is the team credit's reward on the same episode,
    and info's terms are the team means."""
    goals = np.array([[5.0, 0.0], [10.0, 5.0]])
    before, after = np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([[1.0, 0.0], [10.0, 0.0]])
    kw = dict(robot_vel=np.zeros((2, 2)), goals=goals, reached_before=np.zeros(2, bool),
              reached_now=np.zeros(2, bool), collided=np.zeros(2, bool), success=False,
              robot_pos_before=before, shaping_target="matching")
    own = reward_terms(after, shaping_credit="own", **kw)
    np.testing.assert_allclose(own["shaping_progress"], [1.0, 0.0], atol=1e-12)
    assert reward_terms(after, **kw)["shaping_progress"] == pytest.approx(0.5)
    assert {k: v for k, v in own.items() if k != "shaping_progress"} == \
        {k: v for k, v in reward_terms(after, **kw).items() if k != "shaping_progress"}
    opts = dict(n_robots=3, n_goals=2, shaping_target="matching", shaping_metric="geodesic",
                terrain="cross_corridor", seed=4, record=False)
    team_env, own_env = nav(**opts), nav(shaping_credit="own", **opts)
    team_env.reset(), own_env.reset()
    rng, differ = np.random.default_rng(0), 0
    for _ in range(30):
        a = rng.uniform(-2, 2, size=(3, 2))
        _, r_team, *_, info_team = team_env.step(a)
        _, r_own, *_, info_own = own_env.step(a)
        assert r_team.shape == r_own.shape == (3,) and np.all(r_team == r_team[0])
        assert r_own.mean() == pytest.approx(r_team[0], abs=1e-12)
        assert sum(info_own["reward_terms"].values()) == pytest.approx(r_own.mean(), abs=1e-12)
        assert info_own["reward_terms"]["shaping_progress"] == pytest.approx(
            info_team["reward_terms"]["shaping_progress"], abs=1e-12)
        differ += np.ptp(r_own) > 1e-6
    assert differ > 20
    assert own_env.ep_return == pytest.approx(team_env.ep_return, abs=1e-9)
    with pytest.raises(ValueError, match="per-robot shaping_target"):
        nav(shaping_credit="own")                                  # the 'goals' potential is the team's
    with pytest.raises(ValueError, match="shaping_credit must be one of"):
        nav(shaping_target="matching", shaping_credit="mine")
    with pytest.raises(ValueError, match="shaping_credit must be one of"):
        reward_terms(after, shaping_credit="mine", **kw)


def test_greedy_matching_pairs_closest_first_and_leftover_robots_take_their_nearest():
    dist = np.array([[[1.0, 2.0], [1.5, 9.0], [0.5, 0.7]]])                # 3 robots, 2 goals
    live, open_ = np.ones((1, 3), bool), np.ones((1, 2), bool)
    # closest pair robot 2-goal 0 (0.5), then robot 0-goal 1 (2.0); robot 1 left over -> its nearest, goal 0
    np.testing.assert_array_equal(greedy_matching(dist, live, open_), [[1, 0, 0]])
    open_[0, 0] = False                                                     # only goal 1 open
    np.testing.assert_array_equal(greedy_matching(dist, live, open_), [[1, 1, 1]])
    live[0, 2] = False                                                      # a padded robot gets -1
    assert greedy_matching(dist, live, open_)[0, 2] == -1


def test_greedy_matching_equals_the_per_env_loop_it_replaced():
    """Random distances with ties, padded robots and goals, closed goals, empty envs: same indices."""
    rng = np.random.default_rng(4)
    for _ in range(30):
        E, R, G = rng.integers(1, 7), rng.integers(1, 6), rng.integers(1, 6)
        dist = rng.integers(0, 4, size=(E, R, G)).astype(np.float64)         # small integers: many ties
        live, open_ = rng.random((E, R)) < 0.8, rng.random((E, G)) < 0.7
        np.testing.assert_array_equal(greedy_matching(dist, live, open_),
                                      reference_greedy_matching(dist, live, open_))


def test_geodesic_distances_of_several_fields_equal_each_fields_own():
    """sim.geodesic.distances over fields of different shapes and target counts (one with a
    walled-in target) gives each field's per-field result (tests/sim_reference.py) bit for bit."""
    walled = World(bounds=(-10, -10, 10, 10))
    for rect in [(-1.3, -1.3, 1.3, -1.0), (-1.3, 1.0, 1.3, 1.3), (-1.3, -1.3, -1.0, 1.3), (1.0, -1.3, 1.3, 1.3)]:
        walled.add_wall(*rect)
    walled.finalize()
    fields = [GeodesicField(_door_world(1.4), [[3.0, 0.0], [-4.0, 5.0], [6.0, -6.0]], inflate=0.0),
              GeodesicField(walled, [[0.0, 0.0], [5.0, 5.0]], inflate=0.0),
              GeodesicField(_door_world(2.0), [[1.0, 1.0]])]
    rng = np.random.default_rng(0)
    points = [rng.uniform(-12, 12, size=(n, 2)) for n in (4, 3, 1)]         # some outside the grid
    for got, f, p in zip(distances(fields, points), fields, points):
        want = reference_distance(f, p)
        assert got.shape == want.shape and got.tobytes() == np.ascontiguousarray(want).tobytes()
    assert np.any(distances(fields[1:2], points[1:2])[0] >= 1e3)             # the fallback was exercised


def test_vec_batched_navigation_equals_the_per_env_reference_code(monkeypatch):
    """A VecEnv (geodesic matching shaping, curriculum, auto-resets) gives the same outputs bit
    for bit as one whose world stepping, geodesic distances and greedy matching are the per-world /
    per-field / per-env code they replaced (tests/sim_reference.py)."""

    def run():
        v = sim.make_vec("navigation", n_envs=3, seed=8, n_robots=(1, 4), n_goals=(1, 4), terrain="curriculum",
                         shaping_metric="geodesic", shaping_target="matching", time_limit_s=1.5, record=False)
        outs, rng = [v.reset()], np.random.default_rng(2)
        for _ in range(30):
            obs, r, te, tr, info = v.step(rng.uniform(-2, 2, size=(v.n_slots, 2)))
            outs.append([obs, r, te, tr, info["final_obs"], [sorted(ep.items()) for ep in info["episodes"]]])
        return outs

    def flat(x):                                        # every array / number of an output, in order
        if isinstance(x, dict):
            return [y for k in sorted(x) for y in [k] + flat(x[k])]
        if isinstance(x, (list, tuple)):
            return [y for v in x for y in flat(v)]
        return [(x.dtype.str, x.shape, x.tobytes()) if isinstance(x, np.ndarray) else repr(x)]
    fast = run()
    monkeypatch.setattr(nav_module, "step_worlds", lambda worlds, n: [reference_step(w, n) for w in worlds])
    monkeypatch.setattr(nav_module, "distances", lambda fields, pts: [reference_distance(f, p)
                                                                      for f, p in zip(fields, pts)])
    monkeypatch.setattr(nav_reward, "greedy_matching", reference_greedy_matching)
    slow = run()
    assert sum(len(o[-1]) for o in fast[1:]) >= 3                           # resets were exercised
    for k, (a, b) in enumerate(zip(fast, slow)):
        assert flat(a) == flat(b), k


def test_collision_term_in_the_env():
    env = nav(n_robots=1, n_goals=1)
    env.reset_to([[0.0, 0.0]], [0.0], [[-20.0, 0.0]], walls=[(0.41, -3, 1.0, 3)])
    obs, r, te, tr, info = env.step(np.array([[2.0, 0.0]]))
    assert info["reward_terms"]["collision"] == pytest.approx(-2.0 * 0.1)
    assert r[0] == pytest.approx(sum(info["reward_terms"].values()))


# ---- bad input --------------------------------------------------------------------------------
def test_bad_actions_raise_and_env_stays_usable():
    env = nav(n_robots=2, n_goals=2)
    env.reset(seed=1)
    for bad in (np.zeros((3, 2)), np.zeros(2), np.full((2, 2), np.nan), np.array([[np.inf, 0], [0, 0]])):
        with pytest.raises(ValueError, match="actions"):
            env.step(bad)
    assert env.steps == 0
    obs, r, te, tr, info = env.step(np.full((2, 2), 5.0))                     # out of range: clipped
    assert env.steps == 1 and np.all(np.hypot(*(env.short_goal_w - env.hist[-2]).T) <= 2.0 + 1e-9)


# ---- reproducibility, reset ------------------------------------------------------------------------
def _rollout(env, seed, n=30):
    obs = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    out = [obs["local"].copy()]
    for _ in range(n):
        obs, r, *_ = env.step(rng.uniform(-2, 2, size=(env.n_agents, 2)))
        out += [obs["local"].copy(), obs["neighbors"].copy(), obs["goals"].copy(), r.copy(),
                env.world.robot_pos.copy()]
    return out


def test_same_seed_same_actions_identical_trajectory_and_reset_rebuilds():
    a = _rollout(nav(n_robots=3, n_goals=2, terrain="obstacles"), seed=5)
    env = nav(n_robots=3, n_goals=2, terrain="obstacles")
    _rollout(env, seed=9)                                    # dirty it: another episode first
    world_before = env.world
    b = _rollout(env, seed=5)
    assert env.world is not world_before
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    c = _rollout(env, seed=6)
    assert not all(np.array_equal(x, y) for x, y in zip(a, c) if x.shape == y.shape)


# ---- curriculum -------------------------------------------------------------------------------
def test_terrain_curriculum_moves_up_on_success_and_down_on_no_goal():
    env = nav(terrain="curriculum", n_robots=1, n_goals=1, time_limit_s=0.1, curriculum_level=3)
    env.reset()
    assert env.current_terrain == "obstacles"
    env.step(np.zeros((1, 2)))                               # one decision, no goal reached -> easier
    assert env.level == 2
    env.reset_to([[0.0, 0.0]], [0.0], [[0.5, 0.0]])          # goal under the robot -> success -> harder
    env.step(np.zeros((1, 2)))
    assert env.level == 3


def test_curriculum_replay_sends_a_top_level_success_to_a_drawn_level():
    from sim.terrains import CURRICULUM
    top = len(CURRICULUM) - 1
    levels = []
    for replay in (False, True):
        env = nav(terrain="curriculum", n_robots=1, n_goals=1, seed=0, curriculum_level=top,
                  curriculum_replay=replay)
        drawn = []
        for _ in range(40):
            env.level = top
            env.reset()
            env.reset_to([[0.0, 0.0]], [0.0], [[0.5, 0.0]])      # goal under the robot -> success
            env.step(np.zeros((1, 2)))
            drawn.append(env.level)
        levels.append(drawn)
    assert levels[0] == [top] * 40                                # without replay the top level is absorbing
    assert set(levels[1]) <= set(range(top + 1)) and len(set(levels[1])) >= 6 and min(levels[1]) <= 1
    # below the top level replay changes nothing: a success still climbs one level
    env = nav(terrain="curriculum", n_robots=1, n_goals=1, seed=0, curriculum_level=3, curriculum_replay=True)
    env.reset()
    env.reset_to([[0.0, 0.0]], [0.0], [[0.5, 0.0]])
    env.step(np.zeros((1, 2)))
    assert env.level == 4


# ---- vectorised batch -------------------------------------------------------------------------------
def test_vec_env_protocol_slots_autoreset_final_obs_and_seeding():
    venv = sim.make_vec("navigation", n_envs=3, seed=4, n_robots=(1, 3), n_goals=(1, 4), time_limit_s=0.5)
    assert venv.max_agents == 3 and venv.n_slots == 9 and venv.action_dim == 2
    obs = venv.reset()
    counts = [e.n_agents for e in venv.envs]
    assert obs["agent_mask"].tolist() == sum(([True] * c + [False] * (3 - c) for c in counts), [])
    Kg = max(e.n_goals for e in venv.envs)
    assert obs["goals"].shape == (9, Kg, 6)                                  # padded to the batch maximum
    assert not obs["goals_mask"][~obs["agent_mask"]].any() and np.all(obs["local"][~obs["agent_mask"]] == 0)
    # env e follows SeedSequence([4, e])
    single = sim.make("navigation", seed=np.random.SeedSequence([4, 1]), n_robots=(1, 3), n_goals=(1, 4),
                      time_limit_s=0.5)
    o1 = single.reset()
    assert np.array_equal(obs["local"][3:3 + single.n_agents], o1["local"])
    rng = np.random.default_rng(0)
    for k in range(5):
        a = rng.uniform(-2, 2, size=(9, 2))
        a[~obs["agent_mask"]] = np.nan                                       # inactive rows are ignored
        prev_mask = obs["agent_mask"].copy()
        obs, r, te, tr, info = venv.step(a)
        assert r.shape == te.shape == tr.shape == (9,)
    assert tr[prev_mask].all() and not te.any()                             # 5 decisions = 0.5 s limit
    assert len(info["episodes"]) == 3
    ep = info["episodes"][0]
    assert {"env", "return", "length", "success", "completion_time_s"} <= set(ep) and ep["length"] == 5
    fo = info["final_obs"]
    assert fo["local"].shape[0] == 9 and np.array_equal(fo["agent_mask"], prev_mask)
    assert all(e.steps == 0 for e in venv.envs)                             # auto-reset happened
    assert not np.array_equal(fo["local"][prev_mask][:, 5], obs["local"][obs["agent_mask"]][:1, 5].repeat(
        prev_mask.sum()))                                                    # time-left: 0 at the end vs 1 anew
    assert np.allclose(fo["local"][prev_mask][:, 5], 0.0) and np.allclose(obs["local"][obs["agent_mask"]][:, 5], 1.0)


def test_vec_env_bad_actions_raise_and_batch_unchanged():
    venv = sim.make_vec("navigation", n_envs=2, seed=0, n_robots=2, n_goals=1)
    venv.reset()
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((3, 2)))
    a = np.zeros((4, 2))
    a[3, 0] = np.nan
    with pytest.raises(ValueError, match="env 1"):
        venv.step(a)
    assert all(e.steps == 0 for e in venv.envs)
    venv.step(np.zeros((4, 2)))
    assert all(e.steps == 1 for e in venv.envs)


def test_vec_fixed_entity_pad():
    venv = sim.make_vec("navigation", n_envs=2, seed=0, n_robots=(1, 4), n_goals=(1, 4), fixed_entity_pad=True)
    obs = venv.reset()
    assert obs["neighbors"].shape[1] == 3 and obs["goals"].shape[1] == 4


# ---- scripted baseline ---------------------------------------------------------------------------
def test_greedy_assignment_spreads_robots_over_goals():
    env = nav(n_robots=2, n_goals=2)
    env.reset_to([[0, 0], [0, 10]], [0, 0], [[0, 12], [3, 0]])
    ag = GreedyBaseline(env)
    assert ag.assign().tolist() == [1, 0]
    a = ag.act(None)
    assert a.shape == (2, 2) and np.all(np.hypot(*a.T) <= 2.0 + 1e-12)
    env.reset_to([[0, 0], [0, 1.5]], [0, 0], [[10, 0]])
    assert ag.assign().tolist() == [0, 0]                     # more robots than goals: all to the nearest
    with pytest.raises(ValueError, match="planner"):
        GreedyBaseline(env, planner="astar")


def test_baseline_solves_an_open_episode_and_grid_planner_escapes_the_dead_end():
    env = nav(n_robots=2, n_goals=2, terrain="open", record=False)
    res = run_episode(env, GreedyBaseline(env), seed=3)
    assert res["success"] and res["completion_time_s"] < 45.0
    env = nav(n_robots=2, n_goals=1, terrain="cross_corridor", record=False)
    res_s = run_episode(env, GreedyBaseline(env, "straight"), seed=0)
    res_g = run_episode(env, GreedyBaseline(env, "grid"), seed=0)
    assert not res_s["success"] and res_g["success"]          # walls block the straight line


def test_resume_continues_the_episode_stream_and_curriculum(tmp_path):
    net = dict(encoder_hidden=(8,), encoder_out=4, policy_hidden=(8,), value_hidden=(8,))
    cfg = PPOConfig(num_steps_per_env=4, num_learning_epochs=1, num_mini_batches=1)
    opts = dict(n_robots=1, n_goals=1, terrain="curriculum", local_map="none", record=False)
    venv = sim.make_vec("navigation", n_envs=2, seed=3, **opts)
    venv.envs[0].level, venv.envs[1].level = 4, 2
    train(venv, tmp_path, iterations=2, config=cfg, network=net, seed=0, stop_after=1, verbose=False, plot=False)
    saved = venv.progress_state()
    fresh = sim.make_vec("navigation", n_envs=2, seed=3, **opts)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        train(fresh, tmp_path, iterations=2, resume=True, seed=0, verbose=False, plot=False)
    assert any("continue the saved episode stream" in str(w.message) for w in caught)
    assert saved["level"] == [4, 2]
    # the resumed batch took over the levels (no episode of 15-30 m ends within iteration 2's 0.4 s)
    assert fresh.progress_state()["level"] == saved["level"]
    other = sim.make_vec("navigation", n_envs=2, seed=3, **opts)
    other.restore_progress(saved)
    assert other.progress_state() == saved
    with pytest.raises(ValueError, match="for 2 envs"):
        sim.make_vec("navigation", n_envs=3, seed=3, **opts).restore_progress(saved)


def _assert_same(got, want):
    assert got.keys() == want.keys()
    for k in got:
        assert got[k].dtype == want[k].dtype and got[k].shape == want[k].shape, k
        assert got[k].tobytes() == np.ascontiguousarray(want[k]).tobytes(), k


@pytest.mark.parametrize("opts", [dict(), dict(comm_radius=3.0), dict(local_map="full", history_steps=0),
                                  dict(local_map="none", n_robots=1), dict(n_robots=(2, 7), n_goals=(1, 9))])
def test_a_lone_env_observation_equals_the_per_env_reference(opts):
    """env.reset / env.step observe through observe_batch (one env); the result is the per-env
    observation code it replaced (tests/sim_reference.py) bit for bit, dtypes and shapes included."""
    opts = dict(dict(n_robots=(1, 4), n_goals=(1, 4), terrain="curriculum", time_limit_s=3.0, record=False), **opts)
    env, rng = nav(seed=3, **opts), np.random.default_rng(4)
    obs, n_resets = env.reset(), 0
    for _ in range(120):
        _assert_same(obs, reference_observation(env))
        obs, _, te, tr, _ = env.step(rng.uniform(-2.5, 2.5, size=(env.n_agents, 2)))
        if te[0] or tr[0]:
            _assert_same(obs, reference_observation(env))
            obs, n_resets = env.reset(), n_resets + 1
    assert n_resets >= 2


def test_a_lone_env_observation_by_hand():
    """Two robots facing +y, one goal: the rows worked out by hand (body frame: x forward, y left)."""
    env = nav(local_map="none", history_steps=1, history_stride=1)
    obs = env.reset_to([[0.0, 0.0], [0.0, 2.0]], [math.pi / 2, math.pi / 2], [[3.0, 0.0]])
    assert set(obs) == {"local", "neighbors", "neighbors_mask", "goals", "goals_mask"}
    np.testing.assert_allclose(obs["local"], [[0, 0, 0, 0, 0, 1.0]] * 2, atol=1e-12)
    np.testing.assert_allclose(obs["neighbors"][0, 0], [2, 0, 1, 0, 0, 0, 2, 0, 2, 0], atol=1e-12)
    np.testing.assert_allclose(obs["neighbors"][1, 0], [-2, 0, 1, 0, 0, 0, -2, 0, -2, 0], atol=1e-12)
    np.testing.assert_allclose(obs["goals"][0, 0], [0, -3, 3, 0, -1, 0], atol=1e-12)       # right of robot 0
    np.testing.assert_allclose(obs["goals"][1, 0, :3], [-2, -3, math.hypot(2, 3)], atol=1e-12)
    assert obs["neighbors_mask"].all() and obs["goals_mask"].all()


@pytest.mark.parametrize("comm_radius", [None, 3.0])
def test_observe_batch_equals_the_per_env_reference_with_zero_padding(comm_radius):
    """Each env's rows of a batch are the per-env reference observation bit for bit, zeros in the padding."""
    envs = [NavigationEnv(n_robots=(1, 4), n_goals=(1, 4), terrain=t, seed=k, comm_radius=comm_radius,
                          record=False)
            for k, t in enumerate(["open", "rooms", "obstacles", "open", "cross_corridor"])]
    rng = np.random.default_rng(0)
    for env in envs:
        env.reset()
        for _ in range(int(rng.integers(1, 12))):
            env.step(rng.uniform(-2, 2, size=(env.n_agents, 2)))
    M = 4
    for Kn, Kg in [(3, 4), (5, 6)]:
        batch = observe_batch(envs, M, Kn, Kg)
        assert batch["neighbors"].shape[1] == Kn and batch["goals"].shape[1] == Kg
        for e, env in enumerate(envs):
            o, A = reference_observation(env), env.n_agents
            rows = slice(e * M, e * M + A)
            np.testing.assert_array_equal(batch["local"][rows], o["local"])
            assert batch["agent_mask"][rows].all() and not batch["agent_mask"][e * M + A:(e + 1) * M].any()
            assert not batch["local"][e * M + A:(e + 1) * M].any()
            for c in ("neighbors", "goals"):
                k = o[c].shape[1]
                np.testing.assert_array_equal(batch[c][rows, :k], o[c])
                np.testing.assert_array_equal(batch[c + "_mask"][rows, :k], o[c + "_mask"])
                assert not batch[c][rows, k:].any() and not batch[c + "_mask"][rows, k:].any()
                assert not batch[c][e * M + A:(e + 1) * M].any()


@pytest.mark.parametrize("batched", [True, False])
def test_vec_keeps_the_observation_it_returned(batched):
    """VecEnv._obs is the observation the last reset/step returned, on both stepping paths, also
    across auto-resets: the current observation of every env, never a stale one."""
    v = sim.make_vec("navigation", n_envs=3, seed=2, n_robots=(1, 4), n_goals=(1, 4), time_limit_s=0.5)
    if not batched:
        v._observe_batch = None
    obs, rng, n_ended = v.reset(), np.random.default_rng(0), 0
    for _ in range(12):
        assert v._obs is obs
        K = {"neighbors": obs["neighbors"].shape[1], "goals": obs["goals"].shape[1]}
        _assert_same(obs, observe_batch(v.envs, v.max_agents, K["neighbors"], K["goals"]))
        obs, _, _, _, info = v.step(rng.uniform(-2, 2, size=(v.n_slots, 2)))
        n_ended += len(info["episodes"])
    assert n_ended >= 3


@pytest.mark.parametrize("fixed_entity_pad", [False, True])
@pytest.mark.parametrize("credit", [{}, dict(shaping_target="matching", shaping_credit="own"),
                                    dict(shaping_target="matching_held", shaping_credit="own",
                                         shaping_metric="geodesic")])
def test_vec_batched_step_equals_per_env_step(fixed_entity_pad, credit):
    """VecEnv's one-pass observation path gives the per-env path's outputs bit for bit,
    auto-resets (final_obs, episodes) included; with the own shaping credit too (rewards per robot)."""

    def make():
        return sim.make_vec("navigation", n_envs=3, seed=5, n_robots=(1, 4), n_goals=(1, 4),
                            terrain="curriculum", time_limit_s=1.5, record=False,
                            fixed_entity_pad=fixed_entity_pad, **credit)
    fast, slow = make(), make()
    assert fast._observe_batch is not None
    slow._observe_batch = None                      # force the per-env path
    o_f, o_s = fast.reset(), slow.reset()
    rng = np.random.default_rng(1)
    n_ended = 0
    for _ in range(40):
        a = rng.uniform(-2, 2, size=(fast.n_slots, 2))
        out_f, out_s = fast.step(a), slow.step(a)
        for x, y in zip(out_f[1:4], out_s[1:4]):                 # reward, terminated, truncated
            np.testing.assert_array_equal(x, y)
        for got, want in ((out_f[0], out_s[0]), (out_f[4]["final_obs"], out_s[4]["final_obs"])):
            assert got.keys() == want.keys()
            for k in got:
                np.testing.assert_array_equal(got[k], want[k])
        assert len(out_f[4]["episodes"]) == len(out_s[4]["episodes"])
        for ep_f, ep_s in zip(out_f[4]["episodes"], out_s[4]["episodes"]):
            assert ep_f.keys() == ep_s.keys()
            for k in ep_f:
                assert ep_f[k] == ep_s[k] or (ep_f[k] != ep_f[k] and ep_s[k] != ep_s[k]), k   # NaN == NaN
        n_ended += len(out_f[4]["episodes"])
    assert n_ended >= 3                             # resets were exercised


# ---- geodesic shaping field --------------------------------------------------------------------
def _door_world(door_m):
    w = World(bounds=(-10, -10, 10, 10))                       # a wall along x = 0 with one door
    w.add_wall(-0.15, -10, 0.15, 3.0)
    w.add_wall(-0.15, 3.0 + door_m, 0.15, 10)
    w.add_robot(-3, 0, 0.0)
    return w.finalize()


def test_geodesic_field_goes_through_a_narrow_door_and_is_smooth():
    f = GeodesicField(_door_world(1.4), [[3.0, 0.0]], inflate=SHAPING_INFLATE)   # the hardest rooms' door
    d = f.distance(np.array([[-3.0, 0.0], [3.0, 0.0]]))[:, 0]
    straight, via_door_edge = 6.0, 2 * math.hypot(3.0, 3.0)
    assert via_door_edge - 0.5 < d[0] < via_door_edge + 1.0 and d[0] > straight   # around the wall
    assert d[1] < 0.5                                                              # at the goal
    xs = np.linspace(-6.0, -1.0, 200)                       # along a line on one side: no jumps
    line = f.distance(np.stack([xs, np.zeros_like(xs)], -1))[:, 0]
    assert np.all(np.abs(np.diff(line)) <= (xs[1] - xs[0]) * 1.5 + 1e-9)


def test_geodesic_field_of_a_walled_in_goal_stays_finite():
    w = World(bounds=(-10, -10, 10, 10))
    for rect in [(-1.3, -1.3, 1.3, -1.0), (-1.3, 1.0, 1.3, 1.3), (-1.3, -1.3, -1.0, 1.3), (1.0, -1.3, 1.3, 1.3)]:
        w.add_wall(*rect)
    w.add_robot(-5, 0, 0.0)
    f = GeodesicField(w.finalize(), [[0.0, 0.0]], inflate=0.0)
    d = f.distance(np.array([[-5.0, 0.0], [-4.0, 0.0]]))[:, 0]
    assert np.all(np.isfinite(d)) and np.all(d >= 1e3)
    assert d[0] - d[1] == pytest.approx(1.0)               # the fallback still decreases towards the goal


def test_geodesic_shaping_reaches_every_curriculum_goal():
    """The shaping grid connects every level of the curriculum: no robot start reads a goal as unreachable."""
    for terrain, difficulty in CURRICULUM:
        for seed in range(3):
            env = nav(terrain=terrain, difficulty=difficulty, n_robots=4, n_goals=4, seed=seed,
                      shaping_metric="geodesic")
            env.reset()
            assert np.all(env._path_d < 1e3), (terrain, difficulty, seed)


def test_step_batch_refuses_envs_with_different_reward_options():
    a, b = nav(n_robots=1, n_goals=1, seed=0), nav(n_robots=1, n_goals=1, seed=1, shaping_target="matching")
    a.reset(), b.reset()
    with pytest.raises(ValueError, match="share"):
        step_batch([a, b], [np.zeros((1, 2)), np.zeros((1, 2))])
    assert a.steps == 0 and b.steps == 0                    # nothing moved


def test_entity_order_distance_sorts_each_robots_entities_nearest_first_and_keeps_the_rest():
    """entity_order='distance': the same entity rows and masks as index order, per robot sorted
    nearest first with padding last; a GEE cannot tell (max-pool), so only the order differs."""
    kw = dict(n_robots=4, n_goals=3, terrain="open", seed=3)
    a, b = sim.make("navigation", **kw), sim.make("navigation", entity_order="distance", **kw)
    oa, ob = a.reset(seed=3), b.reset(seed=3)
    np.testing.assert_array_equal(oa["local"], ob["local"])
    for c in ("neighbors", "goals"):
        for r in range(4):
            m = oa[c + "_mask"][r]
            assert ob[c + "_mask"][r].sum() == m.sum()
            d = np.hypot(ob[c][r, :, 0], ob[c][r, :, 1])[ob[c + "_mask"][r]]
            assert np.all(np.diff(d) >= 0)
            key = lambda rows: sorted(map(tuple, rows))     # noqa: E731  same rows as a set
            assert key(oa[c][r][m]) == key(ob[c][r][ob[c + "_mask"][r]])
    # ordering actually changed something in this episode (else the test proves nothing)
    assert any(not np.array_equal(oa[c], ob[c]) for c in ("neighbors", "goals"))
    with pytest.raises(ValueError, match="entity_order"):
        sim.make("navigation", entity_order="random")
