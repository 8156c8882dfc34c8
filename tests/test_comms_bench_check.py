"""benchmarks/bench_comms.py counts lost updates: its checker must flag them (synthetic logs).

A checker that never fires would print "0 lost updates" for any hub; these
hand-made logs have known answers. No timing is measured here.
"""

import importlib.util
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]


def load_bench():
    spec = importlib.util.spec_from_file_location("bench_comms", ROOT / "benchmarks" / "bench_comms.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def robot(acks, reads, t_leave=float("inf")):
    return {"acks": acks, "reads": reads, "t_leave": t_leave}


def test_lost_update_checker_flags_stale_and_missing_replies_only():
    lost_updates = load_bench().lost_updates
    acks_1 = [(1.0, 1), (2.0, 2)]                  # robot 1's updates 1 and 2, acknowledged at t = 1, 2 s
    fine = robot([], [(0.5, 0.6, {}),              # before any ack of robot 1: nothing to check
                      (1.5, 1.6, {1: 1}),          # update 1 was acknowledged: seen
                      (2.5, 2.6, {1: 2})])         # update 2 was acknowledged: seen
    assert lost_updates({1: robot(acks_1, []), 2: fine}) == (0, 2)
    stale = robot([], [(2.5, 2.6, {1: 1})])        # holds update 1 although 2 was acknowledged
    assert lost_updates({1: robot(acks_1, []), 2: stale}) == (1, 1)
    missing = robot([], [(2.5, 2.6, {})])          # robot 1 absent while it was on the hub
    assert lost_updates({1: robot(acks_1, [], t_leave=3.0), 2: missing}) == (1, 1)
    # robot 1 had left (unsubscribed) before this reply came back: rightly absent, not checked
    assert lost_updates({1: robot(acks_1, [], t_leave=2.55), 2: missing}) == (0, 0)
    # but an old sequence is a loss whenever it was read
    assert lost_updates({1: robot(acks_1, [], t_leave=2.55), 2: stale}) == (1, 1)
