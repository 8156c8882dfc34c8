"""reports/navigation/completion_gap.py: the map regions, a route's class and its detour, on constructed paths."""

import importlib.util
import pathlib

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("completion_gap", ROOT / "reports" / "navigation" / "completion_gap.py")
completion_gap = importlib.util.module_from_spec(spec)
spec.loader.exec_module(completion_gap)


@pytest.mark.parametrize("point, name", [((3, 3), "bottom-left"), ((3, 29), "top-left"), ((29, 29), "top-right"),
                                         ((29, 3), "bottom-right"), ((16, 16), "centre"), ((16, 5), "corridor"),
                                         ((5, 16), "corridor")])
def test_region_names_the_four_rooms_the_centre_and_the_corridor_arms(point, name):
    assert completion_gap.region(np.array(point, float)) == name


def line(*corners, n=20):
    """A path through the given corners (m), n points per leg."""
    corners = np.array(corners, float)
    return np.vstack([np.linspace(a, b, n) for a, b in zip(corners[:-1], corners[1:])])


def test_route_tells_the_centre_from_a_neighbour_room_and_an_arm():
    via_centre = line((28, 3), (16, 7), (16, 16), (7, 16), (7, 25))
    via_room = line((28, 3), (16, 7), (7, 7), (7, 16), (7, 25))
    arm_only = line((28, 3), (16, 7), (16, 12))
    assert completion_gap.regions_visited(via_centre) == ["bottom-right", "corridor", "centre", "corridor", "top-left"]
    assert completion_gap.route(via_centre) == "centre"
    assert completion_gap.route(via_room) == "via bottom-left"
    assert completion_gap.route(arm_only) == "never"
    # from an arm straight into the target room, never through the centre square or another room
    assert completion_gap.route(line((10, 16), (7, 16), (7, 25))) == "other"


def test_detour_is_the_path_length_over_the_shortest_up_to_the_reach_step():
    path = line((0, 0), (3, 0), (3, 4), n=11)          # 3 m then 4 m, 22 points
    assert completion_gap.detour(path, len(path) - 1, 5.0) == pytest.approx(7.0 / 5.0)
    assert completion_gap.detour(path, 10, 3.0) == pytest.approx(1.0)    # only the first leg


def test_visits_other_goal_ignores_the_goal_it_is_asked_about():
    goals = np.array([[0.0, 0.0], [10.0, 0.0]])
    path = line((0, 5), (10, 0.5))
    assert not completion_gap.visits_other_goal(path, goals, goal=1)       # near goal 1 only
    assert completion_gap.visits_other_goal(path, goals, goal=0)


def test_progress_per_metre_is_one_down_the_shortest_way_and_zero_across_it():
    goal = np.array([10.0, 0.0])
    across = line((0, -3), (0, 3), n=7)                       # 6 m across the line to the goal, symmetric about it
    straight = line((0, 3), (6, 3), n=7)                      # then 6 m towards it
    path = np.vstack([across, straight[1:]])
    dist = np.linalg.norm(path - goal, axis=1)               # open ground: the geodesic distance is the straight one
    before, after = completion_gap.progress_per_metre(dist, path, len(across) - 1)
    assert abs(before) < 1e-12                               # symmetric about the goal's axis: no net progress
    assert after == pytest.approx((dist[len(across) - 1] - dist[-1]) / 6.0)
    assert 0.9 < after <= 1.0


def test_the_way_round_the_closed_centre_is_longer_than_the_shortest_on_the_test_map():
    import sim
    env = sim.make("navigation", terrain="cross_corridor", n_robots=1, n_goals=3)
    env.reset(seed=1000)
    start, goal = env.world.robot_pos[0], env.goals[completion_gap.DIAGONAL_GOAL]
    shortest = float(completion_gap.GeodesicField(env.world, [goal]).distance(start)[0, 0])
    closed = completion_gap.shortest_without_centre(env.world, start, goal)
    assert completion_gap.region(start) == "bottom-right" and completion_gap.region(goal) == "top-left"
    assert shortest + 0.1 < closed < shortest + 5.0          # through a neighbour room: a little longer
    # a goal in a neighbour room is reached without the centre: closing it changes nothing
    near = env.goals[0]
    assert completion_gap.shortest_without_centre(env.world, start, near) == pytest.approx(
        float(completion_gap.GeodesicField(env.world, [near]).distance(start)[0, 0]))
