"""Why matches against the bot end in draws: how long the ball sits still, where, and who is on it.

    OPENBLAS_NUM_THREADS=1 python reports/soccer/probes/stuck_scan.py TEAM [--matches 100] [--stuck-s 10]
        [--field-edge wall|slope] [--sheet-seed S --sheet OUT.png]

TEAM is a soccer checkpoint (Beta-mean actions) or ``bot`` (the full-strength scripted bot as the
learning team). The opponents are the env's full-strength ``"bot"``; single 3-v-3 matches seeded
10000 + k, the side each team defends drawn per match as in training.

A *stuck* spell is a run of decisions in which the ball stays within 0.5 m of where the run began
(world frame). Per match the script keeps the longest spell, where the ball was during it (a
*corner*: within 1.5 m of a side wall and of an end wall, ball centre; *wall*: within 1.0 m of one
wall; else *open*), in whose half (the team's own half or the half it attacks), and in what share
of the spell's decisions a robot of each team touched the ball; and how idle the team is: the share
of its robot-decisions with a speed below 0.1 m/s (world frame, after the decision). It prints one line
per match and a summary of the draws whose longest spell lasts at least ``--stuck-s`` seconds.
``--sheet-seed S --sheet OUT.png``: instead, play match seed S and write 12 evenly spaced frames of it
as one picture.
"""

import argparse
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from rl import load_policy  # noqa: E402
from sim.soccer import FIELD_EDGES, FIELD_HALF  # noqa: E402
from sim.soccer_bot import SoccerBot  # noqa: E402

SEED0 = 10000
STILL_M = 0.5                      # m, the ball within this of a spell's first position counts as still
IDLE_MPS = 0.1                     # m/s, a robot slower than this after a decision counts as idle
CORNER_M, WALL_M = 1.5, 1.0        # m, ball centre to the walls (see the docstring)


def longest_spell(ball_pos):
    """(first, last) decision indices of the longest run in which ``ball_pos (T, 2)`` stays within STILL_M
    of the run's first position."""
    best, start = (0, 0), 0
    for t in range(1, len(ball_pos)):
        if np.hypot(*(ball_pos[t] - ball_pos[start])) > STILL_M:
            start = t
        if t - start > best[1] - best[0]:
            best = (start, t)
    return best


def where(p, attack_goal):
    """'corner', 'wall' or 'open', and 'own half' or 'attacked half', for ball position p (2,) m."""
    gap = np.asarray(FIELD_HALF) - np.abs(p)                   # to the end wall (x) and side wall (y)
    place = "corner" if (gap < CORNER_M).all() else "wall" if (gap < WALL_M).any() else "open"
    half = "attacked half" if p[0] * np.sign(attack_goal[0]) > 0 else "own half"
    return place, half


def contact_sheet(env, path, frames=12, columns=4):
    """12 evenly spaced frames of ``env``'s recorded match as one PNG at ``path``."""
    import tempfile

    from PIL import Image
    with tempfile.TemporaryDirectory() as tmp:
        gif = Image.open(env.render(pathlib.Path(tmp) / "match.gif"))
        shots = []
        for i in np.linspace(0, gif.n_frames - 1, frames).round().astype(int):
            gif.seek(int(i))
            shots.append(gif.convert("RGB").resize((gif.width // 2, gif.height // 2)))
    w, h = shots[0].size
    sheet = Image.new("RGB", (w * columns, h * -(-frames // columns)), "white")
    for k, shot in enumerate(shots):
        sheet.paste(shot, ((k % columns) * w, (k // columns) * h))
    sheet.save(path)


def play(team, seed, edge, record=False):
    """One match; returns the finished env (``record``: it can render the match) and a dict: ``ball (T, 2)``
    m (world frame, after each decision), ``mine (T,)`` / ``theirs (T,)`` bool (a robot of the team / of
    the bot touched the ball), ``idle`` the team's share of robot-decisions below IDLE_MPS."""
    env = sim.make("soccer", n_robots=3, n_opponents=3, opponent="bot", seed=seed, record=record,
                   field_edge=edge)
    obs = env.reset(seed=seed)
    if isinstance(team, SoccerBot):
        team.reset(seed + 1)
    A = env.n_agents
    ball, mine, theirs, idle = [], [], [], []
    while not env.done:
        a = team(env.world_state()) if isinstance(team, SoccerBot) else team.act(obs, deterministic=True)
        obs = env.step(a)[0]
        touch = env.world.contact_robot_ball
        ball.append(env.world.ball_pos.copy())
        mine.append(bool(touch[:A].any()))
        theirs.append(bool(touch[A:].any()))
        idle.append(np.hypot(*env.world.robot_vel[:A].T) < IDLE_MPS)
    return env, {"ball": np.array(ball), "mine": np.array(mine), "theirs": np.array(theirs),
                 "idle": float(np.mean(idle))}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("team", help="a soccer checkpoint, or bot")
    ap.add_argument("--matches", type=int, default=100)
    ap.add_argument("--stuck-s", type=float, default=10.0, help="a draw's spell this long counts as stuck")
    ap.add_argument("--field-edge", choices=FIELD_EDGES, default="wall", help="the field's edge (default wall)")
    ap.add_argument("--sheet-seed", type=int, default=None, help="draw this match seed instead")
    ap.add_argument("--sheet", default=None, help="where --sheet-seed's picture goes (.png)")
    args = ap.parse_args()
    if args.matches < 1 or args.stuck_s <= 0:
        raise SystemExit("--matches must be >= 1 and --stuck-s > 0")
    if (args.sheet_seed is None) != (args.sheet is None):
        raise SystemExit("--sheet-seed and --sheet go together")
    team = SoccerBot() if args.team == "bot" else load_policy(args.team)
    if args.sheet is not None:
        env, _ = play(team, args.sheet_seed, args.field_edge, record=True)
        contact_sheet(env, args.sheet)
        print(f"match seed {args.sheet_seed}: {env.outcome}; 12 frames in {args.sheet}")
        return
    rows = []
    for k in range(args.matches):
        env, m = play(team, SEED0 + k, args.field_edge)
        outcome, ball, idle = env.outcome, m["ball"], m["idle"]
        t0, t1 = longest_spell(ball)
        place, half = where(ball[t0:t1 + 1].mean(axis=0), env.attack_goal)
        row = {"seed": SEED0 + k, "outcome": outcome, "spell_s": (t1 - t0) * env.dt, "place": place, "half": half,
               "team_touch": m["mine"][t0:t1 + 1].mean(), "opp_touch": m["theirs"][t0:t1 + 1].mean(),
               "end_in_spell": t1 == len(ball) - 1, "idle": idle}
        rows.append(row)
        print(f"{row['seed']} {outcome:4s} longest still spell {row['spell_s']:5.1f} s"
              f"{' (to the end)' if row['end_in_spell'] else ''}: {place}, {half}; touched in "
              f"{row['team_touch']:.0%} of it by the team, {row['opp_touch']:.0%} by the bot; team idle "
              f"{idle:.0%}", flush=True)
    n = len(rows)
    tally = {o: sum(r["outcome"] == o for r in rows) for o in ("win", "draw", "loss")}
    draws = [r for r in rows if r["outcome"] == "draw"]
    stuck = [r for r in draws if r["spell_s"] >= args.stuck_s]
    print(f"\n{args.team} against the bot, field edge {args.field_edge}, {n} matches (seeds {SEED0}..{SEED0 + n - 1}): "
          f"wins {tally['win']}, draws {tally['draw']}, losses {tally['loss']}")
    print("team idle (share of robot-decisions below 0.1 m/s), median over matches: " + ", ".join(
        f"in {o}{'es' if o == 'loss' else 's'} {np.median([r['idle'] for r in rows if r['outcome'] == o]):.0%}"
        for o in ("win", "draw", "loss") if tally[o]))
    print(f"draws whose ball sat still for >= {args.stuck_s:g} s: {len(stuck)} of {len(draws)}")
    for key in ("place", "half"):
        values = sorted({r[key] for r in stuck})
        print(f"  by {key}: " + ", ".join(f"{v} {sum(r[key] == v for r in stuck)}" for v in values))
    if stuck:
        print(f"  touched by the bot in >= half the spell: {sum(r['opp_touch'] >= 0.5 for r in stuck)}; "
              f"by the team: {sum(r['team_touch'] >= 0.5 for r in stuck)}; spell lasting to the end: "
              f"{sum(r['end_in_spell'] for r in stuck)}; median spell {np.median([r['spell_s'] for r in stuck]):.1f} s")


if __name__ == "__main__":
    main()
