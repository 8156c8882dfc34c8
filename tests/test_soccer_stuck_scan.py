"""reports/soccer/probes/stuck_scan.py: the still-ball spell and where it lies, on constructed traces."""

import importlib.util
import pathlib

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("stuck_scan", ROOT / "reports" / "soccer" / "probes" / "stuck_scan.py")
stuck_scan = importlib.util.module_from_spec(spec)
spec.loader.exec_module(stuck_scan)


def test_longest_spell_is_the_longest_run_within_half_a_metre_of_its_start():
    moving = np.stack([np.linspace(0.0, 10.0, 11), np.zeros(11)], -1)         # 1 m per decision
    still = np.tile([[8.7, 5.6]], (6, 1)) + np.array([[0.0, 0.0], [0.1, 0], [0.2, 0], [0.3, 0], [0.4, 0], [0.45, 0]])
    trace = np.vstack([moving, still, [[0.0, 0.0]], np.tile([[1.0, 1.0]], (3, 1))])
    assert stuck_scan.longest_spell(trace) == (11, 16)                  # the six decisions within 0.5 m of (8.7, 5.6)
    assert stuck_scan.longest_spell(moving) == (0, 0)


def test_where_names_corner_wall_or_open_and_the_half_from_the_attacked_goal():
    assert stuck_scan.where(np.array([8.0, 5.0]), np.array([8.0, 0.0])) == ("corner", "attacked half")
    assert stuck_scan.where(np.array([8.0, 5.0]), np.array([-8.0, 0.0])) == ("corner", "own half")
    assert stuck_scan.where(np.array([-2.0, -5.5]), np.array([8.0, 0.0])) == ("wall", "own half")
    assert stuck_scan.where(np.array([3.0, 1.0]), np.array([-8.0, 0.0])) == ("open", "own half")
