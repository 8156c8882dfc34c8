"""``multientity reproduce soccer``: the soccer report (paper § "Soccer", the neighbour-awareness
study: an aware 3-vs-3 team beats a neighbour-unaware one in 86.4 % of matches).

    multientity reproduce soccer                          # runs/reproduce_soccer/soccer.md (+ soccer/)
    multientity reproduce soccer --matches 40             # a quick look
    multientity reproduce soccer --update-reports         # regenerate the shipped reports/soccer.md

With ``--aware`` (default ``checkpoints/soccer_gee.npz``) and ``--unaware``
(``checkpoints/soccer_unaware.npz``), 3 robots against 3, Beta-mean actions on both sides,
it plays ``--matches`` (500) matches of each pairing:

- aware vs unaware, with the aware policy as the learning team and the unaware one as the
  opponents, and the mirror (unaware as the team, aware as the opponents) on the same seeds:
  the aware team's wins, draws and losses over both (1,000 matches by default), with Wilson 95 %
  intervals of its win rate over all matches and over the decided ones (wins / (wins + losses));
- each policy against the scripted bot (``sim/soccer_bot.py``) and against robots that stand
  still: the fixed yardsticks of training.

Match k of a pairing is env k of a VecEnv seeded ``--seed`` (kick-off ball velocity and which side
the team defends drawn per match), the same k for every pairing. One aware-vs-unaware match is
rendered as a GIF, and up to ``--event-matches`` (150) further single matches (seeds 10000 + k) are
searched for a pass and a rebound off an opponent by the aware team, and for the unaware team running
into itself (:mod:`multientity.soccer_events`); each found moment becomes a GIF (a pass from 1 s
before the release to 2 s after the reception, the others 3 s either side). A hand-written
``soccer_observations.md`` beside the report (what each GIF shows, written from the frames) is
appended to it. Nothing is written before the options and both checkpoints have been checked.
"""

from __future__ import annotations

import json
import pathlib
import time

import numpy as np

import sim
from gee.checkpoint import write_json_atomic, write_text_atomic
from multientity.cli import checkout_relative, report_folder
from multientity.evaluation import wilson_interval
from multientity.soccer_events import (event_window, find_collisions, find_passes, find_rebounds, record_match,
                                      render_window)
from rl import evaluate, load_policy

ROOT = pathlib.Path(__file__).resolve().parents[1]
HELP = "the soccer report: aware vs neighbour-unaware 3 v 3 matches, each against the bot and still robots"
PAPER_AWARE_WIN = 0.864
EVENT_MATCHES = 150  # the shipped pair's first pass is in match 46 (reports/soccer/probes/pass_scan.md)
DEFAULTS = {"aware": ROOT / "checkpoints" / "soccer_gee.npz", "unaware": ROOT / "checkpoints" / "soccer_unaware.npz"}


def policy_labels(aware_path, unaware_path):
    """The two policies' names for the report: each file's name, or, where the two names are the same
    (``run_a/policy.npz``, ``run_b/policy.npz``), as many trailing folders as tell them apart."""
    a, u = pathlib.Path(aware_path).parts, pathlib.Path(unaware_path).parts
    for k in range(1, max(len(a), len(u)) + 1):
        la, lu = "/".join(a[-k:]), "/".join(u[-k:])
        if la != lu:
            return la, lu
    return la, lu


def add_arguments(parser):
    parser.add_argument("--aware", default=str(DEFAULTS["aware"]), help="aware policy (default %(default)s)")
    parser.add_argument("--unaware", default=str(DEFAULTS["unaware"]), help="unaware policy (default %(default)s)")
    parser.add_argument("--matches", type=int, default=500, help="matches per pairing (default 500)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the matches' VecEnv (default 0)")
    parser.add_argument("--no-gif", action="store_true", help="skip the GIFs (the match and the events)")
    parser.add_argument("--jobs", type=int, default=1,
                        help="worker processes for the pairings (default 1; the outcomes do not depend on it)")
    parser.add_argument("--event-matches", type=int, default=EVENT_MATCHES,
                        help=f"single matches searched for each event GIF (default {EVENT_MATCHES}; 0 skips the search)")
    parser.add_argument("--out", default=None, help="report folder (default runs/reproduce_soccer)")
    parser.add_argument("--update-reports", action="store_true", help="write reports/soccer.md and reports/soccer/")


def load_soccer_policy(path, role):
    policy = load_policy(path)
    extra = policy.spec.get("extra", {})
    if extra.get("task") != "soccer":
        raise ValueError(f"--{role} {path}: a {extra.get('task')!r} policy, not a soccer one")
    opts = extra.get("env_options", {})
    aware = (opts.get("observe_teammates", True), opts.get("observe_opponents", True))
    if (role == "aware") != all(aware):
        raise ValueError(f"--{role} {path}: trained with observe_teammates/opponents = {aware}")
    return policy, aware


def _flags(aware):
    return {"observe_teammates": aware[0], "observe_opponents": aware[1]}


def ball_features(*players):
    """The env's ``ball_features`` for a match of these players (policies; "bot" / "still" have no
    observation): what the policies were trained with. ValueError if two policies differ, since one
    env gives both teams one row layout."""
    seen = {bool(p.spec.get("extra", {}).get("env_options", {}).get("ball_features", False))
            for p in players if not isinstance(p, str)}
    if len(seen) > 1:
        raise ValueError("these soccer policies were trained with and without ball_features; "
                         "one match needs one observation layout")
    return seen.pop() if seen else False


def field_edge(*players):
    """The env's ``field_edge`` for a match of these players (policies; "bot" / "still" play on any field):
    the field they were trained on. ValueError if two policies were trained on different fields."""
    seen = {p.spec.get("extra", {}).get("env_options", {}).get("field_edge", "wall")
            for p in players if not isinstance(p, str)}
    if len(seen) > 1:
        raise ValueError(f"these soccer policies were trained on different fields ({sorted(seen)}); "
                         "one match has one field")
    return seen.pop() if seen else "wall"


def kick_restitution(*players):
    """The env's ``kick_restitution`` for a match of these players: the one the policies were trained
    with (0 for "bot" / "still" alone). ValueError if two policies were trained with different ones."""
    seen = {float(p.spec.get("extra", {}).get("env_options", {}).get("kick_restitution", 0.0))
            for p in players if not isinstance(p, str)}
    if len(seen) > 1:
        raise ValueError(f"these soccer policies were trained with different kick restitutions ({sorted(seen)}); "
                         "one match has one ball")
    return seen.pop() if seen else 0.0


def match_options(*players):
    """The env options a match of these players needs from their training: ``ball_features``,
    ``field_edge``, ``kick_restitution`` (ValueError where two policies disagree)."""
    return dict(ball_features=ball_features(*players), field_edge=field_edge(*players),
                kick_restitution=kick_restitution(*players))


def play(team, opponent, matches, seed, deterministic=True, edge=None, kick=None):
    """Outcomes (list of 'win'/'draw'/'loss', team's side) of ``matches`` 3 v 3 matches.

    team: (policy, aware flags); opponent: (policy, aware flags), or "bot" / "still".
    deterministic: the team acts with the Beta mean (the report's rule), else it samples its actions
    (generator seeded by ``seed``); a policy opponent always acts with the mean. edge: the field's
    ``field_edge`` and kick: the ball's ``kick_restitution`` (None: the ones the policies were trained with)."""
    policy, aware = team
    other = opponent if isinstance(opponent, str) else opponent[0]
    kw = dict(n_robots=3, n_opponents=3, record=False, **_flags(aware), **match_options(policy, other))
    if edge is not None:
        kw["field_edge"] = edge
    if kick is not None:
        kw["kick_restitution"] = kick
    if isinstance(opponent, str):
        kw["opponent"] = opponent
    else:
        kw.update(opponent=opponent[0], opponent_observe_teammates=opponent[1][0],
                  opponent_observe_opponents=opponent[1][1])
    venv = sim.make_vec("soccer", n_envs=matches, seed=seed, **kw)
    return [e["outcome"] for e in evaluate(policy, venv, deterministic, seed)["first_episodes"]]


def play_all(pairings, matches, seed, jobs):
    """``play`` for each (key, team, opponent) of ``pairings``, in this process (``jobs`` 1) or in
    ``jobs`` worker processes; yields (key, outcomes) in the order given. Each pairing is its own
    seeded VecEnv, so the outcomes do not depend on ``jobs``."""
    keys, teams, opps = zip(*pairings)
    n = len(keys)
    if jobs == 1:
        yield from zip(keys, map(play, teams, opps, [matches] * n, [seed] * n))
        return
    from concurrent.futures import ProcessPoolExecutor
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        yield from zip(keys, pool.map(play, teams, opps, [matches] * n, [seed] * n))


def tally(outcomes):
    n = len(outcomes)
    out = {o: sum(x == o for x in outcomes) for o in ("win", "draw", "loss")}
    lo, hi = wilson_interval(out["win"], n)
    decided = out["win"] + out["loss"]
    dlo, dhi = wilson_interval(out["win"], decided) if decided else (float("nan"), float("nan"))
    return dict(out, matches=n, win_rate=out["win"] / n, win_ci95=[lo, hi], decided=decided,
                decided_win_rate=out["win"] / decided if decided else float("nan"), decided_win_ci95=[dlo, dhi])


def _row(label, t):
    lo, hi = t["win_ci95"]
    return (f"| {label} | {t['matches']} | {t['win']} ({t['win'] / t['matches']:.1%}) | "
            f"{t['draw']} ({t['draw'] / t['matches']:.1%}) | {t['loss']} ({t['loss'] / t['matches']:.1%}) | "
            f"{100 * lo:.1f}-{100 * hi:.1f} % | {_decided_cell(t)} |")


def _decided_cell(t):
    if not t["decided"]:
        return "no match decided"
    lo, hi = t["decided_win_ci95"]
    return f"{t['decided_win_rate']:.1%} of {t['decided']} ({100 * lo:.1f}-{100 * hi:.1f} %)"


def _decided(t):
    if not t["decided"]:
        return "No match was decided."
    lo, hi = t["decided_win_ci95"]
    return (f"Of the {t['decided']} decided matches (a goal before the time limit) the aware team won "
            f"**{t['decided_win_rate']:.1%}** ({100 * lo:.1f}-{100 * hi:.1f} %; target 80 %).")


EVENTS = (  # (name, who plays as the learning team, detector, what the GIF shows)
    ("pass", "aware", find_passes, "the aware team passes: the ball goes from one robot to a teammate"),
    ("rebound", "aware", find_rebounds, "the ball, played by the aware team, bounces back off an opponent"),
    ("collision", "unaware", find_collisions, "two robots of the unaware team run into each other"),
)
EVENT_SEED = 10000


def find_events(aware, unaware, n_matches, folder):
    """Search single aware-vs-unaware matches (seeds EVENT_SEED + k, k < n_matches) for each of EVENTS;
    write a GIF around the first one found (and remove an older run's GIF of an event not found, so the
    folder never shows a moment the report does not list). Returns one dict per event (found or not)."""
    teams = {"aware": (aware, unaware), "unaware": (unaware, aware)}
    traces, found = {}, []
    for name, side, detect, text in EVENTS:
        team, opp = teams[side]
        kw = dict(n_robots=3, n_opponents=3, opponent=opp[0], opponent_observe_teammates=opp[1][0],
                  opponent_observe_opponents=opp[1][1], **_flags(team[1]), **match_options(team[0], opp[0]))
        row = {"event": name, "team": side, "shows": text, "searched": n_matches, "found": False}
        for k in range(n_matches):
            seed = EVENT_SEED + k
            if (side, seed) not in traces:
                traces[(side, seed)] = record_match(team[0], seed, kw)
            env, trace = traces[(side, seed)]
            hits = detect(trace)
            if hits:
                hit = hits[0]
                t, before, after = event_window(name, hit, env.dt)
                path = render_window(env, folder / f"{name}.gif", t, before_s=before, after_s=after,
                                     title=f"{name}: {side} team (blue), seed {seed}")
                row.update(found=True, seed=seed, time_s=round(t * env.dt, 1), detail=_jsonable(hit),
                           gif=path.name, matches_searched=k + 1, what=_describe(name, hit, env.dt))
                break
        if not row["found"]:
            (folder / f"{name}.gif").unlink(missing_ok=True)
        found.append(row)
        print(f"event {name}: " + (f"seed {row['seed']} at {row['time_s']} s" if row["found"]
                                   else f"not found in {n_matches} matches"), flush=True)
    return found


def _describe(name, hit, dt):
    """One line on what the detector saw (robot indices as in the world: the blue team first)."""
    if name == "pass":
        return (f"robot {hit['from']} lets go at {hit['t_release'] * dt:.1f} s, teammate {hit['to']} takes the "
                f"ball at {hit['t_receive'] * dt:.1f} s, {hit['travel_m']:.1f} m away")
    if name == "rebound":
        return (f"robot {hit['by']} plays the ball, it hits opponent robot {hit['off']} at {hit['t_touch'] * dt:.1f} s "
                f"and leaves at {np.degrees(np.arccos(np.clip(hit['cos'], -1, 1))):.0f} degrees to its path")
    return f"robots {hit['robots'][0]} and {hit['robots'][1]} touch at {hit['t'] * dt:.1f} s"


def _jsonable(d):
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def _event_lines(events, n_matches):
    L = ["", "## Moments", "",
         f"Each GIF shows the first such moment found in single matches seeded {EVENT_SEED} + k (at most "
         f"{n_matches}; `multientity/soccer_events.py` says how each is detected): a pass from 1 s before the "
         "release to 2 s after the reception, the others 3 s either side. The team named plays blue."]
    for e in events:
        if e["found"]:
            L += ["", f"- **{e['event']}** ({e['shows']}): match seed {e['seed']}: {e['what']} — "
                      f"![{e['event']}](soccer/{e['gif']})"]
        else:
            L += ["", f"- **{e['event']}** ({e['shows']}): not found in {e['searched']} matches."]
    return L


def run(args) -> int:
    if args.matches < 1:
        raise ValueError(f"--matches must be >= 1, got {args.matches}")
    if args.jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {args.jobs}")
    if args.event_matches < 0:
        raise ValueError(f"--event-matches must be >= 0, got {args.event_matches}")
    aware = load_soccer_policy(args.aware, "aware")
    unaware = load_soccer_policy(args.unaware, "unaware")
    match_options(aware[0], unaware[0])            # one observation layout, field and ball, before any match
    out = pathlib.Path(report_folder(args, "runs/reproduce_soccer", ROOT / "reports"))
    t0 = time.perf_counter()
    res = {}
    pairings = (("aware_vs_unaware", aware, unaware), ("unaware_vs_aware", unaware, aware),
                ("aware_vs_bot", aware, "bot"), ("unaware_vs_bot", unaware, "bot"),
                ("aware_vs_still", aware, "still"), ("unaware_vs_still", unaware, "still"))
    for key, outcomes in play_all(pairings, args.matches, args.seed, args.jobs):
        res[key] = outcomes
        print(f"{key}: {tally(outcomes)}", flush=True)
    mirrored = [{"win": "loss", "loss": "win", "draw": "draw"}[o] for o in res["unaware_vs_aware"]]
    both = tally(res["aware_vs_unaware"] + mirrored)
    tallies = {k: tally(v) for k, v in res.items()}
    (out / "soccer").mkdir(parents=True, exist_ok=True)
    gif = None
    if not args.no_gif:
        env = sim.make("soccer", n_robots=3, n_opponents=3, record=True, opponent=unaware[0],
                       opponent_observe_teammates=False, opponent_observe_opponents=False, **_flags(aware[1]),
                       **match_options(aware[0], unaware[0]))
        obs = env.reset(seed=args.seed)
        while not env.done:
            obs = env.step(aware[0].act(obs, deterministic=True))[0]
        gif = env.render(out / "soccer" / "aware_vs_unaware.gif",
                         title=f"aware (blue) v unaware (purple){': ' + env.outcome if env.outcome else ''}")
    events = find_events(aware, unaware, args.event_matches, out / "soccer") if not args.no_gif else []
    summary = {"aware": checkout_relative(args.aware), "unaware": checkout_relative(args.unaware),
               "matches": args.matches, "seed": args.seed,
               "aware_vs_unaware_both_roles": both, "pairings": tallies, "paper_aware_win_rate": PAPER_AWARE_WIN,
               "events": events,
               "seconds": time.perf_counter() - t0}
    write_json_atomic(out / "soccer" / "results.json", summary)
    lo, hi = both["win_ci95"]
    verdict = ("inside" if lo <= PAPER_AWARE_WIN <= hi else "above" if PAPER_AWARE_WIN > hi else "below")
    lines = [
        "# Soccer: the neighbour-awareness study",
        "",
        "Generated by `multientity reproduce soccer"
        + (f" --matches {args.matches}" if args.matches != 500 else "")
        + (f" --seed {args.seed}" if args.seed != 0 else "")
        + (f" --event-matches {args.event_matches}" if args.event_matches != EVENT_MATCHES and not args.no_gif else "")
        + (" --no-gif" if args.no_gif else "") + "` from "
        "`{}` (aware) and `{}` (unaware); ".format(*policy_labels(args.aware, args.unaware)) +
        "3 robots against 3, Beta-mean actions on both sides, match k of every pairing from the same seed.",
        "",
        "## Aware against unaware",
        "",
        f"Over both roles ({both['matches']} matches: the aware policy as the learning team, then as the "
        f"opponents on the same seeds), the aware team won **{both['win_rate']:.1%}** "
        f"(95 % interval {100 * lo:.1f}-{100 * hi:.1f} %), drew {both['draw'] / both['matches']:.1%} and lost "
        f"{both['loss'] / both['matches']:.1%}. The paper reports {PAPER_AWARE_WIN:.1%}, which lies {verdict} "
        "that interval. " + _decided(both),
        "",
        "| team vs opponents | matches | team wins | draws | team losses | win rate 95 % | "
        "decided matches: win rate (95 %) |",
        "|---|---|---|---|---|---|---|",
        _row("aware vs unaware", tallies["aware_vs_unaware"]),
        _row("unaware vs aware", tallies["unaware_vs_aware"]),
        _row("aware vs the bot", tallies["aware_vs_bot"]),
        _row("unaware vs the bot", tallies["unaware_vs_bot"]),
        _row("aware vs still robots", tallies["aware_vs_still"]),
        _row("unaware vs still robots", tallies["unaware_vs_still"]),
        "",
        "A draw is a match that reaches the time limit (45 s) without a goal.",
    ]
    if gif is not None:
        lines += ["", f"![aware (blue) against unaware (purple)](soccer/{pathlib.Path(gif).name})"]
    lines += _event_lines(events, args.event_matches) if not args.no_gif else []
    notes = out / "soccer_observations.md"
    if notes.is_file():
        lines += ["", notes.read_text().strip()]
    write_text_atomic(out / "soccer.md", "\n".join(lines) + "\n")
    print(f"report: {out / 'soccer.md'}")
    return 0
