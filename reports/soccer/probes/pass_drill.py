"""Does a soccer team pass when its ball carrier is blocked and a teammate stands free? A constructed drill.

    OPENBLAS_NUM_THREADS=1 python reports/soccer/probes/pass_drill.py CKPT [CKPT ...] [--opponent still|bot]
        [--drills 100] [--seconds 10] [--gif OUT.gif [--gif-drill K]]

No match of ``multientity reproduce soccer`` showed a pass (``pass_scan.py``: one robot does all
the team's touching in most matches). This asks the policy in the situation that most invites
one. Drill k (seed 20000 + k) starts a 3-v-3 match with ``reset_to``; the team defends the left
goal, so it attacks the goal at (+8, 0) m (world frame, metres):

- the ball at rest at (bx, by), bx ~ U(-2, 2), by ~ U(-2.5, 2.5);
- the carrier (robot 0) 0.7 m behind it at (bx - 0.7, by), facing the attacked goal (yaw 0);
- the three opponents in a wall across the carrier's way, 1.5 m in front of the ball, 0.9 m apart
  (y = by - 0.9, by, by + 0.9), facing the carrier;
- the free teammate (robot 1) ahead on the open side: x ~ U(3.5, 6), |y| ~ U(2.5, 4.5) on the side
  of the field's centre line away from the ball's y (a random side if by = 0), facing the ball;
- the third teammate (robot 2) back at (bx - 4, -sign(y1) * 2), facing the attacked goal.

The match is played for ``--seconds`` (the policy sees the full 45-s clock, as at a kick-off)
with Beta-mean actions on both sides, by ``record_from`` of the report's event search. Per
policy it prints how many drills had a pass (``find_passes``: the next team robot to touch the
ball after robot i lets go is a teammate j, the ball rolled >= 1.5 m, received within 3 s),
how many of them went from the carrier to the free teammate, how many drills ended with a goal
for the team (and which robot last touched the ball before it) and how many robots of the team
touched the ball at all, and where the free teammate went: its median distance (m) to the attacked
goal at the start, after 3 s and at the end, and in how many drills it ended farther from that goal
than it started; then, per policy, each drill's end (``W`` a goal for the team, ``L`` one
against it, ``.`` neither within ``--seconds``). ``--opponent bot``: the scripted opponent plays the wall's robots
instead of leaving them standing. ``--gif OUT.gif``: draw the first policy's first drill with a
pass (1 s before the release to 2 s after the reception), or, if none, its drill 0 from the
start for ``--seconds``; ``--gif-drill K``: draw drill K from the start instead.
"""

import argparse
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from multientity.cmd_reproduce_soccer import match_options  # noqa: E402
from multientity.soccer_events import event_window, find_passes, record_from, render_window, touch_runs  # noqa: E402
from rl import load_policy  # noqa: E402

DRILL_SEED = 20000
MAX_GAP_S = 3.0


def drill_start(k):
    """The situation of drill k: (team_pos (3, 2), team_yaw (3,), opponent_pos (3, 2), opponent_yaw (3,),
    ball_pos (2,)), world frame, metres and radians, the team attacking the goal at (+8, 0)."""
    rng = np.random.default_rng(DRILL_SEED + k)
    bx, by = rng.uniform(-2.0, 2.0), rng.uniform(-2.5, 2.5)
    side = -np.sign(by) if by != 0 else rng.choice([-1.0, 1.0])
    free = np.array([rng.uniform(3.5, 6.0), side * rng.uniform(2.5, 4.5)])
    team = np.array([[bx - 0.7, by], free, [bx - 4.0, -side * 2.0]])
    yaw_free = np.arctan2(by - free[1], bx - free[0])
    opp = np.array([[bx + 1.5, by + dy] for dy in (-0.9, 0.0, 0.9)])
    return team, np.array([0.0, yaw_free, 0.0]), opp, np.full(3, np.pi), np.array([bx, by])


def play_drill(policy, k, opponent, seconds, record=False):
    """Play drill k for ``seconds`` on the field and with the observation layout ``policy`` was trained
    with; returns (env, trace) as :func:`record_from` gives them."""
    env = sim.make("soccer", n_robots=3, n_opponents=3, opponent=opponent, record=record,
                   **match_options(policy), **observes(policy))
    team, team_yaw, opp, opp_yaw, ball = drill_start(k)
    obs = env.reset_to(team, team_yaw, opp, opp_yaw, ball, defend_side="left", bot_seed=DRILL_SEED + k)
    return env, record_from(env, obs, policy, max_decisions=int(round(seconds / env.dt)))


def observes(policy):
    opts = policy.spec.get("extra", {}).get("env_options", {})
    return {"observe_teammates": opts.get("observe_teammates", True),
            "observe_opponents": opts.get("observe_opponents", True)}


def last_team_toucher(trace):
    """The team robot whose touch came last before the trace's end (None: the team never touched it)."""
    runs = [r for r in touch_runs(trace["touch"]) if r[0] < trace["n_team"]]
    return max(runs, key=lambda r: r[2])[0] if runs else None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--opponent", default="still", choices=("still", "bot"))
    ap.add_argument("--drills", type=int, default=100)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--gif", default=None, help="draw the first policy's first pass (or its drill 0) here")
    ap.add_argument("--gif-drill", type=int, default=None, help="with --gif: draw this drill from the start")
    args = ap.parse_args()
    if args.drills < 1 or args.seconds <= 0:
        raise SystemExit(f"--drills must be >= 1 and --seconds > 0, got {args.drills} and {args.seconds}")
    if args.gif_drill is not None and (args.gif is None or args.gif_drill < 0):
        raise SystemExit("--gif-drill needs --gif and a drill index >= 0")
    print(f"pass drill: {args.drills} drills (seeds {DRILL_SEED}+k) of {args.seconds:g} s, opponents: "
          f"{args.opponent}; a pass = next team touch by a teammate, ball rolled >= 1.5 m, within {MAX_GAP_S:g} s")
    print()
    print("| policy | drills with a pass | carrier to free teammate | goals for the team (last touch: carrier / "
          "free / back) | goals against | team robots touching the ball: 1 / 2 / 3 | free teammate to the "
          "attacked goal: start / 3 s / end (median m); drills it ended farther |")
    print("|---|---|---|---|---|---|---|")
    gif_done, ends = args.gif is None, []
    for ck in args.checkpoints:
        policy = load_policy(ck)
        with_pass = carrier_to_free = against = 0
        scorers, touching, end, free_dist = [0, 0, 0, 0], [0, 0, 0, 0], "", []     # scorers[3]: nobody
        first = None
        for k in range(args.drills):
            env, trace = play_drill(policy, k, args.opponent, args.seconds)
            passes = find_passes(trace, max_gap_s=MAX_GAP_S)
            with_pass += bool(passes)
            carrier_to_free += any(p["from"] == 0 and p["to"] == 1 for p in passes)
            if passes and first is None:
                first = (k, passes[0])
            if trace["outcome"] == "win":            # a goal the team never touched counts as nobody's
                who = last_team_toucher(trace)
                scorers[3 if who is None else who] += 1
            against += trace["outcome"] == "loss"
            end += {"win": "W", "loss": "L"}.get(trace["outcome"], ".")
            touching[int(trace["touch"][:, :3].any(axis=0).sum())] += 1
            to_goal = np.linalg.norm(trace["team_pos"][:, 1] - env.attack_goal, axis=1)      # (T,) m
            start = np.linalg.norm(drill_start(k)[0][1] - env.attack_goal)
            free_dist.append((start, to_goal[min(len(to_goal), int(round(3.0 / env.dt))) - 1], to_goal[-1]))
        nobody = f"; nobody: {scorers[3]}" if scorers[3] else ""
        print(f"| `{ck}` | {with_pass} | {carrier_to_free} | {sum(scorers)} ({scorers[0]} / {scorers[1]} / "
              f"{scorers[2]}{nobody}) | {against} | {touching[1]} / {touching[2]} / {touching[3]} (none: {touching[0]}) | "
              + " / ".join(f"{x:.1f}" for x in np.median(free_dist, axis=0))
              + f"; {sum(e > s0 for s0, _, e in free_dist)} of {args.drills} |")
        ends.append(f"`{ck}`: {end}")
        if not gif_done:
            k = args.gif_drill if args.gif_drill is not None else first[0] if first else 0
            env, trace = play_drill(policy, k, args.opponent, args.seconds, record=True)
            if first and args.gif_drill is None:
                t, before, after = event_window("pass", first[1], env.dt)
                path = render_window(env, args.gif, t, before_s=before, after_s=after,
                                     title=f"pass drill {k}: robot {first[1]['from']} to robot {first[1]['to']}")
            else:
                path = env.render(args.gif, window=(0.0, args.seconds), title=f"pass drill {k}")
            what = ("as asked" if args.gif_drill is not None else "its first pass" if first
                    else "no pass in any drill: drill 0")
            gif_line = f"GIF of the first policy: {path} (drill {k}, {what})"
            gif_done = True
    print()
    print(f"Each drill's end within {args.seconds:g} s (W: a goal for the team, L: against it, .: neither), drills 0-{args.drills - 1}:")
    print()
    for line in ends:
        print(f"- {line}")
    if args.gif is not None:
        print()
        print(gif_line)


if __name__ == "__main__":
    main()
