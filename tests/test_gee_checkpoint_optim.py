"""Checkpoints (atomic, data-only, clear errors) and the optimizer pieces."""

import json
import os
import zipfile

import numpy as np
import pytest

from gee import (ActorCritic, Adam, CheckpointError, clip_grad_norm, load_actor_critic,
                 load_checkpoint, save_actor_critic, save_checkpoint)


def tiny(seed=0, **kw):
    return ActorCritic(4, {"goals": 3}, 2, encoder_hidden=(5,), encoder_out=3,
                       policy_hidden=(6,), value_hidden=(6,), seed=seed, **kw)


def test_round_trip_restores_parameters_and_spec(tmp_path):
    ac = tiny(seed=1)
    path = save_actor_critic(tmp_path / "p.npz", ac, {"task": "navigation"},
                             extra={"optim/t": np.array(3)})
    ac2, spec, extra = load_actor_critic(path, expect={"task": "navigation"})
    for k in ac.params:
        np.testing.assert_array_equal(ac.params[k], ac2.params[k])
    assert spec["task"] == "navigation" and spec["architecture"] == ac.spec()
    assert spec["format"] == "multientity-checkpoint-v1" and "numpy" in spec["versions"]
    assert int(extra["optim/t"]) == 3
    assert not list(tmp_path.glob("*.tmp")), "temporary file left behind"
    from gee.checkpoint import default_file_mode
    assert (path.stat().st_mode & 0o777) == default_file_mode(), "mode of a plain open(), not mkstemp's 0600"


def test_category_order_survives_the_round_trip(tmp_path):
    # The order of categories fixes the policy's input layout; it must not be
    # sorted away ("neighbors" after "goals" here on purpose).
    rng = np.random.default_rng(0)
    ac = ActorCritic(2, {"neighbors": 3, "goals": 2}, 1, encoder_hidden=(4,), encoder_out=3,
                     policy_hidden=(5,), value_hidden=(5,), seed=0)
    obs = {"local": rng.standard_normal((2, 2)), "neighbors": rng.standard_normal((2, 3, 3)),
           "neighbors_mask": np.ones((2, 3), bool), "goals": rng.standard_normal((2, 2, 2)),
           "goals_mask": np.ones((2, 2), bool)}
    ac2, _, _ = load_actor_critic(save_actor_critic(tmp_path / "o.npz", ac))
    assert ac2.categories == ["neighbors", "goals"]
    np.testing.assert_array_equal(ac.forward(obs)["alpha"], ac2.forward(obs)["alpha"])


def test_file_is_plain_data(tmp_path):
    path = save_actor_critic(tmp_path / "p.npz", tiny())
    with np.load(path, allow_pickle=False) as z:          # loads without pickle
        assert "__spec__" in z.files
        json.loads(z["__spec__"].tobytes())


def test_missing_truncated_corrupted_and_foreign_files(tmp_path):
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "none.npz")
    good = save_actor_critic(tmp_path / "good.npz", tiny())
    data = good.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated, corrupted"):
        load_checkpoint(tmp_path / "trunc.npz")
    # flip bytes inside a stored array: the zip CRC catches it
    corrupt = bytearray(data)
    with zipfile.ZipFile(good) as zf:
        info = zf.getinfo("params/policy.0.weight.npy")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 200
    corrupt[start:start + 8] = b"\xff" * 8
    (tmp_path / "corrupt.npz").write_bytes(bytes(corrupt))
    with pytest.raises(CheckpointError, match="truncated, corrupted"):
        load_checkpoint(tmp_path / "corrupt.npz")
    np.savez(tmp_path / "foreign.npz", a=np.zeros(3))
    with pytest.raises(CheckpointError, match="not a multientity checkpoint"):
        load_checkpoint(tmp_path / "foreign.npz")
    (tmp_path / "text.npz").write_text("hello")
    with pytest.raises(CheckpointError, match="truncated, corrupted"):
        load_checkpoint(tmp_path / "text.npz")


def test_mismatches_are_named(tmp_path):
    path = save_actor_critic(tmp_path / "p.npz", tiny(), {"task": "navigation"})
    with pytest.raises(CheckpointError, match="task is 'navigation', expected 'packing'"):
        load_actor_critic(path, expect={"task": "packing"})
    with pytest.raises(CheckpointError, match="architecture mismatch"):
        load_actor_critic(path, expect={"architecture": {"encoder": "concat"}})
    # parameters of another architecture under a spec that claims this one
    other = ActorCritic(4, {"goals": 3}, 2, encoder_hidden=(7,), encoder_out=3,
                        policy_hidden=(6,), value_hidden=(6,))
    save_checkpoint(tmp_path / "lie.npz", other.params, {"architecture": tiny().spec()})
    with pytest.raises(CheckpointError, match="shape mismatch.*encoders.goals.mlp.0.weight"):
        load_actor_critic(tmp_path / "lie.npz")
    params = dict(tiny().params)
    params.pop("value.2.bias")
    save_checkpoint(tmp_path / "missing.npz", params, {"architecture": tiny().spec()})
    with pytest.raises(CheckpointError, match=r"missing \['value.2.bias'\]"):
        load_actor_critic(tmp_path / "missing.npz")
    bad = {k: v.copy() for k, v in tiny().params.items()}
    bad["policy.0.bias"][0] = np.nan
    save_checkpoint(tmp_path / "nan.npz", bad, {"architecture": tiny().spec()})
    with pytest.raises(CheckpointError, match="NaN"):
        load_actor_critic(tmp_path / "nan.npz")
    save_checkpoint(tmp_path / "noarch.npz", tiny().params, {"task": "x"})
    with pytest.raises(CheckpointError, match="no 'architecture'"):
        load_actor_critic(tmp_path / "noarch.npz")


def test_save_rejects_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match=".npz"):
        save_checkpoint(tmp_path / "p.pkl", {}, {})
    with pytest.raises(ValueError, match="JSON"):
        save_checkpoint(tmp_path / "p.npz", {}, {"f": object()})
    with pytest.raises(ValueError, match="reserved"):
        save_checkpoint(tmp_path / "p.npz", {}, {}, extra={"params/x": np.zeros(1)})


def test_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    path = save_actor_critic(tmp_path / "p.npz", tiny(seed=1))
    before = path.read_bytes()

    def boom(*a, **k):
        raise OSError("disk full")
    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(OSError, match="disk full"):
        save_actor_critic(path, tiny(seed=2))
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["p.npz"]


def test_adam_matches_hand_computed_steps():
    p = {"w": np.array([1.0, -2.0])}
    opt = Adam(p, lr=0.1)
    g1, g2 = np.array([0.5, -1.0]), np.array([0.1, 0.2])
    opt.step({"w": g1})
    # step 1: m_hat = g, v_hat = g^2  =>  update = lr * g / (|g| + eps)
    np.testing.assert_allclose(p["w"], [1.0 - 0.1 * 0.5 / (0.5 + 1e-8), -2.0 + 0.1 * 1.0 / (1.0 + 1e-8)])
    w1 = p["w"].copy()
    opt.step({"w": g2})
    m = 0.9 * 0.1 * g1 + 0.1 * g2
    v = 0.999 * 0.001 * g1 ** 2 + 0.001 * g2 ** 2
    upd = 0.1 * (m / (1 - 0.81)) / (np.sqrt(v / (1 - 0.999 ** 2)) + 1e-8)
    np.testing.assert_allclose(p["w"], w1 - upd, rtol=1e-14)
    state = opt.state_dict()
    opt2 = Adam({"w": p["w"].copy()}, lr=0.5)
    opt2.load_state_dict(state)
    assert opt2.t == 2 and opt2.lr == 0.1
    with pytest.raises(ValueError, match="different keys"):
        opt.step({"x": g1})
    with pytest.raises(ValueError, match="bad Adam"):
        Adam(p, lr=-1)


def test_clip_grad_norm():
    g = {"a": np.array([3.0, 0.0]), "b": np.array([[4.0]])}
    total = clip_grad_norm(g, 1.0)
    assert total == pytest.approx(5.0)
    assert np.sqrt(g["a"] @ g["a"] + g["b"][0, 0] ** 2) == pytest.approx(1.0, rel=1e-6)
    small = {"a": np.array([0.1])}
    clip_grad_norm(small, 1.0)
    assert small["a"][0] == 0.1                         # untouched below the limit
    with pytest.raises(ValueError, match="max_norm"):
        clip_grad_norm(g, 0)


def test_atomic_path_keeps_the_old_file_on_failure_and_leaves_no_temporary_file(tmp_path):
    from gee.checkpoint import atomic_path, default_file_mode, write_json_atomic, write_text_atomic
    target = tmp_path / "sub" / "out.txt"
    write_text_atomic(target, "old")
    assert target.read_text() == "old"
    assert (target.stat().st_mode & 0o777) == default_file_mode()
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_path(target) as tmp:
            with open(tmp, "w") as f:
                f.write("half of the new")
            raise RuntimeError("boom")
    assert target.read_text() == "old"                          # the old file, whole
    assert sorted(p.name for p in target.parent.iterdir()) == ["out.txt"]   # no temporary file left
    with atomic_path(target, suffix=".png") as a, atomic_path(target, suffix=".png") as b:
        assert a != b and a.endswith(".png") and os.path.dirname(a) == str(target.parent)
        for p in (a, b):
            open(p, "w").close()
    write_json_atomic(tmp_path / "x.json", {"a": [1, 2]})
    assert json.loads((tmp_path / "x.json").read_text()) == {"a": [1, 2]}


def test_ctrl_c_during_a_checkpoint_write_is_raised_after_the_file_is_in_place(tmp_path):
    """A SIGINT that lands inside np.savez used to surface as zipfile's ValueError (exit 2,
    'Can't close the ZIP file ...'); it is now held until the rename, then raised as itself."""
    import signal
    from gee.checkpoint import atomic_path, sigint_held
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)   # as in a terminal
    try:
        path = tmp_path / "c.npz"
        with pytest.raises(KeyboardInterrupt):
            with atomic_path(path, suffix=".npz") as tmp, open(tmp, "wb") as f:
                with zipfile.ZipFile(f, "w") as z, z.open("a.npy", "w") as member:
                    member.write(b"first half")
                    os.kill(os.getpid(), signal.SIGINT)                    # mid-member
                    member.write(b", second half")
        with zipfile.ZipFile(path) as z:
            assert z.read("a.npy") == b"first half, second half"          # finished and renamed
        assert sorted(p.name for p in tmp_path.iterdir()) == ["c.npz"]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler   # handler restored
        # an exception from the block wins over a held Ctrl-C; without one, nothing is raised
        with pytest.raises(RuntimeError, match="boom"):
            with sigint_held():
                os.kill(os.getpid(), signal.SIGINT)
                raise RuntimeError("boom")
        with sigint_held():
            pass
        # a caller's own handler (or an ignored SIGINT) is left alone
        seen = []
        signal.signal(signal.SIGINT, lambda s, f: seen.append(s))
        with sigint_held():
            os.kill(os.getpid(), signal.SIGINT)
            assert seen == [signal.SIGINT]
    finally:
        signal.signal(signal.SIGINT, previous)
