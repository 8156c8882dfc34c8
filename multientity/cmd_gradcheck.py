"""``multientity gradcheck``: rerun the float64 finite-difference checks of
every layer and of the whole actor-critic, and print the relative errors."""

from __future__ import annotations

import numpy as np

from gee import (ELU, MLP, ActorCritic, ConcatEncoder, GlobalEntityEncoder, Linear, MaskedMaxPool, ReLU, Tanh,
                 gradcheck, rel_error, rel_error_norm)

HELP = "check every hand-written gradient against centred finite differences (float64)"


def add_arguments(parser):
    parser.add_argument("--seed", type=int, default=0, help="seed of the random inputs and weights")


def _row(name, err, tol):
    status = "ok" if err <= tol else "FAIL"
    print(f"  {name:38s} {err:9.2e}  (<= {tol:.0e})  {status}")
    return err <= tol


def run(args) -> int:

    rng = np.random.default_rng(args.seed)
    ok = True
    print("per layer (elementwise relative error):")
    x = rng.standard_normal((5, 4))
    dout = rng.standard_normal((5, 3))
    lin = Linear(4, 3, rng)
    lin.forward(x)
    dx = lin.backward(dout)
    ok &= _row("Linear dx", rel_error(dx, gradcheck(lin.forward, x, dout)), 1e-7)
    for k in lin.params:
        ok &= _row(f"Linear d{k}", rel_error(lin.grads[k], gradcheck(lambda _: lin.forward(x), lin.params[k], dout)), 1e-7)
    for act in (ELU, Tanh, ReLU):
        z = rng.standard_normal((6, 5))
        z[np.abs(z) < 1e-3] = 0.5
        layer = act()
        d = rng.standard_normal(z.shape)
        layer.forward(z)
        ok &= _row(f"{act.__name__} dz", rel_error(layer.backward(d), gradcheck(layer.forward, z, d)), 1e-7)
    pool = MaskedMaxPool()
    h = rng.standard_normal((4, 5, 3))
    m = rng.random((4, 5)) < 0.7
    m[:, 0] = True
    dg = rng.standard_normal((4, 3))
    pool.forward(h, m)
    ok &= _row("MaskedMaxPool dh", rel_error(pool.backward(dg), gradcheck(lambda h_: pool.forward(h_, m), h, dg)), 1e-7)
    for cls in (GlobalEntityEncoder, ConcatEncoder):
        enc = cls(3, hidden=(6,), out_dim=4, seed=args.seed)
        xe = rng.standard_normal((3, 4, 3))
        me = np.ones((3, 4), bool)
        me[0, 3] = False
        de = rng.standard_normal((3, 4))
        enc.zero_grad()
        enc.forward(xe, me)
        dxe = enc.backward(de)
        ok &= _row(f"{cls.__name__} dx", rel_error(dxe, gradcheck(lambda x_: enc.forward(x_, me), xe, de)), 1e-7)
        for k, p in enc.params.items():
            ok &= _row(f"{cls.__name__} d{k}", rel_error(enc.grads[k], gradcheck(lambda _: enc.forward(xe, me), p, de)), 1e-7)
    print("whole ActorCritic (whole-array relative error, every parameter and input):")
    ac = ActorCritic(5, {"neighbors": 3, "goals": 2}, 2, encoder_hidden=(6,), encoder_out=4,
                     policy_hidden=(8, 7), value_hidden=(6,), seed=args.seed)
    obs = {"local": rng.standard_normal((3, 5)), "neighbors": rng.standard_normal((3, 4, 3)),
           "neighbors_mask": np.ones((3, 4), bool), "goals": rng.standard_normal((3, 2, 2)),
           "goals_mask": np.ones((3, 2), bool)}
    obs["neighbors_mask"][0, 3] = False
    up = {"alpha": rng.standard_normal((3, 2)), "beta": rng.standard_normal((3, 2)),
          "value": rng.standard_normal(3)}

    def loss():
        o = ac.forward(obs)
        return np.array(sum(float(np.sum(o[k] * up[k])) for k in up))
    ac.zero_grad()
    ac.forward(obs)
    dinp = ac.backward(up)
    worst = 0.0
    for k, p in ac.params.items():
        worst = max(worst, rel_error_norm(ac.grads[k], gradcheck(lambda _: loss(), p, np.array(1.0))))
    ok &= _row(f"all {len(ac.params)} parameter arrays (worst)", worst, 1e-6)
    for k in ("local", "neighbors", "goals"):
        ok &= _row(f"input {k}", rel_error_norm(dinp[k], gradcheck(lambda _: loss(), obs[k], np.array(1.0))), 1e-6)
    print("all gradients agree" if ok else "SOME GRADIENTS DISAGREE")
    return 0 if ok else 1
