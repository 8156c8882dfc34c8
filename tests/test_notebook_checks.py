"""The notebooks' checks catch wrong answers.

Each case below is a plausible student mistake (ignoring the mask, splitting
ties wrongly, a sign error, a transposed matrix, a missing factor). It is put
in place of one solution block of a solution notebook (by block index, found
with the same ``# BEGIN SOLUTION`` / ``# END SOLUTION`` markers as
``notebooks/make_exercises.py``); the other blocks keep their solutions. The
notebook is cut after the cell that holds the check of that exercise, run in
CI mode, and must fail with that check's message.

The cases run as parallel subprocesses (``MULTIENTITY_NB_JOBS``, default the
number of CPUs, at least 2), started together the first time a case is
asked for, and only for the cases pytest selected.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import os
import pathlib
import subprocess
import sys
import tempfile
import textwrap

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "notebooks"))
import make_exercises  # noqa: E402

CELL = "# %%"


@dataclasses.dataclass(frozen=True)
class WrongImplementation:
    """``notebook``'s solution block ``block`` edited by ``edits`` (pairs of
    (old, new) text, each old occurring exactly once in the block) or replaced
    by ``code``; run up to the end of the cell holding ``stop_after``; stderr
    must contain ``expect``."""

    id: str
    notebook: str
    block: int
    stop_after: str
    expect: str
    edits: tuple[tuple[str, str], ...] = ()
    code: str = ""


WRONG = [
    # 01: Linear and masked max-pool backward
    WrongImplementation(
        "01-linear-dW-transposed", "01_gee.py", 0, "check_linear_backward(linear_backward)",
        "exercise 1 (linear_backward): dW", edits=(("dW = dy.T @ x", "dW = x.T @ dy"),)),
    WrongImplementation(
        "01-maxpool-forward-ignores-mask", "01_gee.py", 1, "check_maxpool(maxpool_forward, maxpool_backward)",
        "exercise 2 (maxpool_forward): g vs gee.MaskedMaxPool",
        edits=(("hm = np.where(mask[:, :, None], h, -np.inf)", "hm = h"),)),
    WrongImplementation(
        "01-maxpool-backward-ignores-mask", "01_gee.py", 2, "check_maxpool(maxpool_forward, maxpool_backward)",
        "exercise 2 (maxpool_backward): dh of the padded entities",
        edits=(("winners = (h == g[:, None, :]) & mask[:, :, None]", "winners = h == g[:, None, :]"),)),
    WrongImplementation(
        "01-maxpool-backward-first-argmax-wins", "01_gee.py", 2, "check_maxpool(maxpool_forward, maxpool_backward)",
        "exercise 2 (maxpool_backward): dh at a tie of two real entities",
        code="""
            first = np.where(mask[:, :, None], h, -np.inf).argmax(axis=1)     # (B, H)
            dh = np.zeros_like(h)
            np.put_along_axis(dh, first[:, None, :], dg[:, None, :], axis=1)
            dh *= mask.any(axis=1)[:, None, None]                             # empty rows: no gradient
        """),
    # 02: Beta log-density gradient, surrogate gradient, GAE
    WrongImplementation(
        "02-logprob-grad-digamma-sign", "02_beta_ppo.py", 1, "ra, rb = beta.log_prob_grad(x, a, b)",
        "exercise 1: d log p / d alpha vs rl.beta",
        edits=(("np.log(x) - digamma(a) + psi_ab", "np.log(x) + digamma(a) - psi_ab"),
               ("np.log1p(-x) - digamma(b) + psi_ab", "np.log1p(-x) + digamma(b) - psi_ab"))),
    WrongImplementation(
        "02-surrogate-grad-sum-not-mean", "02_beta_ppo.py", 3, "dlogp = my_surrogate_grad(",
        "exercise 3: d surrogate / d alpha",
        edits=(("np.where(unclipped, -adv * ratio, 0.0) / len(ratio)", "np.where(unclipped, -adv * ratio, 0.0)"),)),
    WrongImplementation(
        "02-gae-carries-advantage-across-episodes", "02_beta_ppo.py", 4, 'check("exercise 4: GAE returns',
        "exercise 4: GAE advantages vs rl.ppo.gae",
        edits=(("running = delta + gamma * lam * nd * running", "running = delta + gamma * lam * running"),)),
    # 03: the body frame
    WrongImplementation(
        "03-to-body-rotation-not-transposed", "03_world.py", 0, 'print("body-frame transform: correct")',
        "exercise (to_body): body-frame vectors vs sim.world.world_to_body",
        edits=(("c * vec_w[..., 0] + s * vec_w[..., 1]", "c * vec_w[..., 0] - s * vec_w[..., 1]"),
               ("-s * vec_w[..., 0] + c * vec_w[..., 1]", "s * vec_w[..., 0] + c * vec_w[..., 1]"))),
    WrongImplementation(
        "03-to-body-stacked-on-the-wrong-axis", "03_world.py", 0, 'print("body-frame transform: correct")',
        "exercise (to_body): body-frame vectors vs sim.world.world_to_body",
        edits=(("], axis=-1)", "])"),)),
    # 04: permuting a category, the Wilson interval
    WrongImplementation(
        "04-permute-leaves-the-mask", "04_navigation.py", 0, "check_permutation(permute_category)",
        "exercise 1 (permute_category): obs['goals_mask'] reordered with its entities",
        edits=(('    out[category + "_mask"] = obs[category + "_mask"][:, perm]\n', ""),)),
    WrongImplementation(
        "04-permute-writes-into-the-callers-arrays", "04_navigation.py", 0, "check_permutation(permute_category)",
        "exercise 1 (permute_category): the input obs must not be modified",
        edits=(("out[category] = obs", "out[category][...] = obs"),
               ('out[category + "_mask"] = obs', 'out[category + "_mask"][...] = obs'))),
    WrongImplementation(
        "04-wilson-centred-on-p", "04_navigation.py", 1, "check_wilson(wilson)",
        "exercise 2 (wilson): (low, high) of wilson(0, 10)",
        edits=(("max(0.0, centre - half), min(1.0, centre + half)", "max(0.0, p - half), min(1.0, p + half)"),)),
    # 05: condensing and the collision Jacobian
    WrongImplementation(
        "05-Mp-missing-dt", "05_mpc.py", 0, "Mv_ref, Mp_ref = prediction_matrices(N, dt)",
        "exercise 1: Mp (positions", edits=(("Mp = dt * (k - j) * (j < k)", "Mp = (k - j) * (j < k)"),)),
    WrongImplementation(
        "05-Mv-counts-the-current-step", "05_mpc.py", 0, "Mv_ref, Mp_ref = prediction_matrices(N, dt)",
        "exercise 1: Mv (velocities", edits=(("Mv = (j < k).astype(float)", "Mv = (j <= k).astype(float)"),)),
    WrongImplementation(
        "05-collision-jacobian-sign-of-j", "05_mpc.py", 1, 'print("matches rows of CentroidMPC',
        "exercise 2: J, the collision-row Jacobian", edits=(("J[:, j] -= val", "J[:, j] += val"),)),
    # 06: fetched states to the GEE's input
    WrongImplementation(
        "06-rotation-not-transposed", "06_hub.py", 0, 'print("neighbours_to_entities: all checks passed")',
        "exercise (neighbours_to_entities): x[0], robot 4",
        edits=(("rot_t = np.array([[c, s], [-s, c]])", "rot_t = np.array([[c, -s], [s, c]])"),)),
    WrongImplementation(
        "06-velocity-left-in-the-world-frame", "06_hub.py", 0, 'print("neighbours_to_entities: all checks passed")',
        "exercise (neighbours_to_entities): x[0], robot 4",
        edits=(("x[k, 4:6] = rot_t @ other[3:5]", "x[k, 4:6] = other[3:5]"),)),
    WrongImplementation(
        "06-relative-heading-reversed", "06_hub.py", 0, 'print("neighbours_to_entities: all checks passed")',
        "exercise (neighbours_to_entities): x[0], robot 4",
        edits=(("dyaw = other[2] - ego_state[2]", "dyaw = ego_state[2] - other[2]"),)),
    # 07: saliency with the layers' backward
    WrongImplementation(
        "07-saliency-routing-ignores-the-mask", "07_packing_saliency.py", 0, "check_saliency(my_saliency)",
        "exercise (my_saliency): boxes S of the padded entities",
        edits=(("won = (hm == g[:, None, :]) & mask[:, :, None]", "won = h == h.max(axis=1)[:, None, :]"),)),
    WrongImplementation(
        "07-saliency-norm-of-the-summed-gradient", "07_packing_saliency.py", 0, "check_saliency(my_saliency)",
        "exercise (my_saliency): boxes S vs ActorCritic.saliency (rows without ties)",
        code="""
            h = enc.mlp.forward(x.reshape(B * K, d)).reshape(B, K, -1)
            hm = np.where(mask[:, :, None], h, -np.inf)
            won = (hm == hm.max(axis=1)[:, None, :]) & mask[:, :, None]
            share = won / np.maximum(won.sum(axis=1, keepdims=True), 1)
            dx = enc.mlp.backward(share.reshape(B * K, -1), param_grads=False).reshape(B, K, d)
            sq = (dx ** 2).sum(axis=2)                    # one backward with every channel at once
        """),
    WrongImplementation(
        "07-saliency-first-argmax-wins", "07_packing_saliency.py", 0, "check_saliency(my_saliency)",
        "exercise (my_saliency): boxes S at two identical entities",
        edits=(("share = won / np.maximum(won.sum(axis=1, keepdims=True), 1)",
                "share = ((np.cumsum(won, axis=1) == 1) & won).astype(float)"),)),
    # 08: soccer reward terms and the self-play draw
    WrongImplementation(
        "08-ball-velocity-towards-own-side", "08_soccer_selfplay.py", 0, "check_reward_terms(my_reward_terms)",
        "exercise 1 (my_reward_terms): ball_velocity",
        edits=(("to_goal = np.asarray(attack_goal, float) - ball_pos", "to_goal = ball_pos - np.asarray(attack_goal, float)"),)),
    WrongImplementation(
        "08-neighbour-term-counts-the-robot-itself", "08_soccer_selfplay.py", 0, "check_reward_terms(my_reward_terms)",
        "exercise 1 (my_reward_terms): neighbor", edits=(("    np.fill_diagonal(gaps, np.inf)\n", ""),)),
    WrongImplementation(
        "08-newest-gets-only-p", "08_soccer_selfplay.py", 1, "check_draw_probabilities(draw_probabilities)",
        "exercise 2 (draw_probabilities): K=",
        edits=(("probs = np.full(K, (1.0 - p_latest) / K)", "probs = np.full(K, (1.0 - p_latest) / max(K - 1, 1))"),
               ("probs[-1] += p_latest", "probs[-1] = p_latest"))),
]


def wrong_script(case: WrongImplementation) -> str:
    """The notebook's source with the wrong block, cut after the check cell."""
    path = make_exercises.HERE / case.notebook
    lines = path.read_text().splitlines(keepends=True)
    blocks = make_exercises.solution_blocks(lines, case.notebook)
    assert 0 <= case.block < len(blocks), f"{case.id}: {case.notebook} has {len(blocks)} solution blocks"
    begin, end, indent = blocks[case.block]

    def replacement(k, indent_):
        if k != case.block:
            return None
        if case.code:
            return [indent_ + line + "\n" if line.strip() else "\n"
                    for line in textwrap.dedent(case.code).strip("\n").split("\n")]
        text = "".join(lines[begin + 1:end])
        for old, new in case.edits:
            assert text.count(old) == 1, f"{case.id}: {old!r} occurs {text.count(old)} times in block {k}"
            text = text.replace(old, new)
        return text.splitlines(keepends=True)

    out = make_exercises.replace_blocks(lines, case.notebook, replacement)
    # cut at the first cell marker after the (last) line holding stop_after,
    # which must come after the edited block
    stop = [i for i, line in enumerate(out) if case.stop_after in line]
    assert stop and stop[-1] > begin, f"{case.id}: {case.stop_after!r} not found after block {case.block}"
    cut = next((i for i in range(stop[-1] + 1, len(out)) if out[i].startswith(CELL)), len(out))
    return "".join(out[:cut])


def _run(case: WrongImplementation, folder: pathlib.Path) -> subprocess.CompletedProcess:
    script = folder / f"{case.id}.py"
    script.write_text(wrong_script(case))
    env = dict(os.environ, MPLBACKEND="Agg", MULTIENTITY_CI="1", OPENBLAS_NUM_THREADS="1")
    return subprocess.run([sys.executable, str(script)], cwd=folder, env=env,
                          capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def results(request):
    """Run every selected case at once; {case id: CompletedProcess}."""
    selected = [item.callspec.params["case"] for item in request.session.items
                if item.module is sys.modules[__name__] and hasattr(item, "callspec")
                and "case" in item.callspec.params]
    jobs = int(os.environ.get("MULTIENTITY_NB_JOBS", max(2, os.cpu_count() or 2)))
    with tempfile.TemporaryDirectory(prefix="nb_wrong_") as tmp, \
            concurrent.futures.ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = {case.id: pool.submit(_run, case, pathlib.Path(tmp)) for case in selected}
        return {cid: f.result() for cid, f in futures.items()}


def test_every_notebook_has_a_wrong_implementation():
    assert {c.notebook for c in WRONG} == {p.name for p in make_exercises.solution_notebooks()}
    assert len({c.id for c in WRONG}) == len(WRONG)


def test_the_scripts_are_built_from_the_markers():
    # every case edits its block and stops at a cell boundary (no run needed)
    for case in WRONG:
        script = wrong_script(case)
        solution = (make_exercises.HERE / case.notebook).read_text()
        assert script != solution[:len(script)], f"{case.id}: nothing was changed"
        assert case.stop_after in script
        compile(script, case.id, "exec")


@pytest.mark.parametrize("case", WRONG, ids=lambda c: c.id)
def test_wrong_implementation_is_caught(case, results):
    proc = results[case.id]
    assert proc.returncode != 0, f"{case.id} passed the checks of {case.notebook}:\n{proc.stdout[-2000:]}"
    assert "AssertionError" in proc.stderr and case.expect in proc.stderr, (
        f"{case.id} failed, but not at the check {case.expect!r}:\n{proc.stderr[-3000:]}")
