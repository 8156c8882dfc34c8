"""The parameter container every network piece derives from, the one
network-from-spec builder, and the package's import boundaries."""

import ast
import importlib.metadata
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import gee
import gee.checkpoint
import gee.layers
import gee.network
from gee import (MLP, ActorCritic, CheckpointError, ConcatEncoder, GlobalEntityEncoder, Linear, Module,
                 build_actor_critic, load_checkpoint, save_actor_critic)

GEE_DIR = pathlib.Path(gee.__file__).resolve().parent


def tiny(**kw):
    return ActorCritic(4, {"neighbors": 3, "goals": 2}, 2, encoder_hidden=(5,), encoder_out=3,
                       policy_hidden=(6,), value_hidden=(6,), **kw)


def fill_grads(module, value=1.5):
    for g in module.grads.values():
        g.fill(value)


# ----------------------------------------------------------------------------
# Module
# ----------------------------------------------------------------------------

def test_register_parameter_owns_the_array_with_a_zero_gradient():
    m = Module()
    w = np.arange(6.0).reshape(2, 3)
    assert m.register_parameter("weight", w) is w
    assert m.params["weight"] is w
    assert m.grads["weight"].shape == w.shape and m.grads["weight"].dtype == w.dtype
    assert not m.grads["weight"].any()
    assert m.n_params() == 6


def test_register_child_lists_references_under_the_prefix_in_order():
    rng = np.random.default_rng(0)
    inner = MLP([3, 4, 2], "elu", rng)
    outer = Module()
    outer.register_child("head", inner)
    assert list(outer.params) == ["head.0.weight", "head.0.bias", "head.2.weight", "head.2.bias"]
    assert list(outer.grads) == list(outer.params)
    for k, v in inner.params.items():
        assert outer.params[f"head.{k}"] is v            # the same array, not a copy
        assert outer.grads[f"head.{k}"] is inner.grads[k]
    outer.params["head.0.bias"] += 1                     # an in-place update reaches the layer
    np.testing.assert_array_equal(outer.params["head.0.bias"], inner.layers[0].params["bias"])


@pytest.mark.parametrize("make", [
    lambda: Linear(3, 2, np.random.default_rng(0)),
    lambda: MLP([3, 5, 2], "tanh", np.random.default_rng(0)),
    lambda: GlobalEntityEncoder(3, hidden=(4,), out_dim=2),
    lambda: ConcatEncoder(3, max_entities=2, hidden=(4,), out_dim=2),
    lambda: tiny(),
    lambda: tiny(encoder="concat"),
])
def test_zero_grad_clears_every_gradient_everywhere(make):
    m = make()
    assert isinstance(m, Module)
    fill_grads(m)
    m.zero_grad()
    for k, g in m.grads.items():
        assert not g.any(), k
    # including the arrays the sub-layers hold themselves
    for layer in getattr(getattr(m, "mlp", m), "layers", []):
        for g in getattr(layer, "grads", {}).values():
            assert not g.any()


def test_zero_grad_of_the_actor_critic_reaches_the_encoders_and_heads():
    ac = tiny()
    fill_grads(ac)
    ac.zero_grad()
    for part in [*ac.encoders.values(), ac.policy, ac.value]:
        for g in part.grads.values():
            assert not g.any()


def test_actor_critic_parameter_names_and_order_are_pinned():
    # Checkpoints and the conformance vectors depend on these names, in this order.
    ac = tiny()
    want = []
    for c in ("neighbors", "goals"):
        want += [f"encoders.{c}.mlp.{i}.{k}" for i in (0, 2) for k in ("weight", "bias")]
    for head in ("policy", "value"):
        want += [f"{head}.{i}.{k}" for i in (0, 2) for k in ("weight", "bias")]
    assert list(ac.params) == want
    assert list(ac.grads) == want
    assert ac.n_params() == sum(v.size for v in ac.params.values())


# ----------------------------------------------------------------------------
# The builder
# ----------------------------------------------------------------------------

@pytest.mark.parametrize("encoder", ["gee", "concat"])
def test_a_checkpoints_architecture_rebuilds_the_same_parameter_names_and_shapes(tmp_path, encoder):
    ac = tiny(encoder=encoder, seed=5, dtype=np.float32)
    params, spec, _ = load_checkpoint(save_actor_critic(tmp_path / "p.npz", ac))
    fresh = build_actor_critic(spec["architecture"])
    assert list(fresh.params) == list(ac.params)
    for k, v in ac.params.items():
        assert fresh.params[k].shape == v.shape and fresh.params[k].dtype == v.dtype, k
    loaded = build_actor_critic(spec["architecture"], params, where="here")
    for k, v in ac.params.items():
        np.testing.assert_array_equal(loaded.params[k], v)


def test_the_builder_names_the_file_on_a_bad_architecture_or_bad_parameters():
    arch = tiny().spec()
    with pytest.raises(CheckpointError, match="f.npz: cannot build its architecture"):
        build_actor_critic(dict(arch, encoder="lstm"), where="f.npz")
    with pytest.raises(CheckpointError, match="f.npz: cannot build its architecture"):
        build_actor_critic(dict(arch, colour="red"), where="f.npz")
    params = {k: v.copy() for k, v in tiny().params.items()}
    params.pop("value.2.bias")
    with pytest.raises(CheckpointError, match=r"f.npz: parameters do not match.*missing \['value.2.bias'\]"):
        build_actor_critic(arch, params, where="f.npz")


def test_rl_policy_uses_the_gee_builder():
    from rl import policy
    assert policy.build_actor_critic is gee.build_actor_critic


# ----------------------------------------------------------------------------
# Package layout
# ----------------------------------------------------------------------------

def test_every_layer_is_importable_from_gee_and_gee_network():
    for name in ("Module", "Linear", "ELU", "Tanh", "ReLU", "MLP", "MaskedMaxPool", "softplus", "ACTIVATIONS"):
        assert getattr(gee.network, name) is getattr(gee.layers, name), name
    for name in gee.network.__all__:
        assert hasattr(gee.network, name), name
        if name != "ACTIVATIONS":
            assert getattr(gee, name) is getattr(gee.network, name), name


def test_gee_imports_nothing_of_the_other_packages():
    code = ("import sys, gee, gee.network, gee.layers, gee.checkpoint, gee.optim, gee.gradcheck; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'multientity', 'rl', 'sim', 'mpc', 'comms'}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_gee_imports_sit_at_the_top_of_each_file():
    # Only optional heavy dependencies may be imported inside a function.
    lazy_ok = {"matplotlib", "torch"}
    for path in sorted(GEE_DIR.glob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for inner in ast.walk(node):
                    if isinstance(inner, ast.Import):
                        names = [a.name for a in inner.names]
                    elif isinstance(inner, ast.ImportFrom):
                        names = [inner.module or ""]
                    else:
                        continue
                    bad = [n for n in names if n.split(".")[0] not in lazy_ok]
                    assert not bad, f"{path.name}:{inner.lineno} imports {bad} inside {node.name}()"


def test_checkpoint_versions_come_from_the_installed_distribution(monkeypatch):
    v = gee.checkpoint._versions()
    assert v["numpy"] == np.__version__
    assert v["multientity"] == importlib.metadata.version("multientity")

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)
    monkeypatch.setattr(importlib.metadata, "version", missing)
    assert gee.checkpoint._versions()["multientity"] == "unknown"
