"""Conformance vectors for ports: inputs, parameters, outputs and every gradient.

    python tests/conformance/make_vectors.py      # rewrites tests/conformance/*.npz

Each file is a plain ``.npz`` (load with ``np.load(path, allow_pickle=False)``),
all float64, with a JSON ``spec`` entry (uint8 bytes) describing the
architecture. Array names:

``gee.npz``  (GlobalEntityEncoder, in_dim 5, hidden (8, 6), out 4, ELU)
  ``x (B, K, d)``, ``mask (B, K)`` bool, ``params/<name>``, ``out (B, H)``,
  ``dout (B, H)`` (the upstream gradient), ``dx (B, K, d)``, ``grads/<name>``.

``actor_critic.npz``  (ActorCritic, local 6, categories neighbors (d 5) and
goals (d 4), action 3; small hidden sizes)
  ``obs/<key>`` (the observation dict, including masks and an empty row),
  ``params/<name>``, ``out/alpha (B, m)``, ``out/beta (B, m)``,
  ``out/value (B,)``, ``dout/alpha``, ``dout/beta``, ``dout/value``,
  ``dinputs/<key>``, ``grads/<name>``.

Parameter names and shapes follow PyTorch (``weight (out, in)``), indices as
in ``nn.Sequential`` of alternating Linear and ELU modules. The upstream
gradient ``dout`` is what the port feeds to its backward (e.g.
``torch.autograd.backward(outputs, douts)``); ``grads`` are what it must get.
Entity values are drawn with gaps so no max-pool tie occurs (ties split the
gradient evenly, like ``torch.amax``; see gee/layers.py).
"""

from __future__ import annotations

import json
import pathlib
import sys

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from gee import ActorCritic, GlobalEntityEncoder  # noqa: E402
from gee_helpers import distinct_inputs  # noqa: E402

GEE_SPEC = dict(in_dim=5, hidden=[8, 6], out_dim=4, activation="elu", seed=11)
AC_SPEC = dict(local_dim=6, entity_dims={"neighbors": 5, "goals": 4}, action_dim=3,
               encoder="gee", encoder_hidden=[8, 6], encoder_out=4, policy_hidden=[10, 9],
               value_hidden=[7], activation="elu", seed=12)


def gee_case() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(2024)
    enc = GlobalEntityEncoder(**GEE_SPEC)
    x = distinct_inputs(rng, (4, 5, 5))
    mask = np.ones((4, 5), dtype=bool)
    mask[1, 3:] = False
    mask[2, :] = False                      # an empty category row
    out = enc.forward(x, mask)
    dout = rng.standard_normal(out.shape)
    enc.zero_grad()
    dx = enc.backward(dout)
    arrays = {"x": x, "mask": mask, "out": out, "dout": dout, "dx": dx}
    arrays.update({f"params/{k}": v.copy() for k, v in enc.params.items()})
    arrays.update({f"grads/{k}": v.copy() for k, v in enc.grads.items()})
    arrays["spec"] = np.frombuffer(json.dumps({"class": "GlobalEntityEncoder", **GEE_SPEC}).encode(), np.uint8)
    return arrays


def actor_critic_case() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(2025)
    ac = ActorCritic(**AC_SPEC)
    B = 5
    obs = {"local": rng.standard_normal((B, 6)),
           "neighbors": distinct_inputs(rng, (B, 4, 5)), "neighbors_mask": np.ones((B, 4), bool),
           "goals": distinct_inputs(rng, (B, 3, 4)), "goals_mask": np.ones((B, 3), bool)}
    obs["neighbors_mask"][0, 2:] = False
    obs["neighbors_mask"][3, :] = False     # a robot alone: no neighbours
    obs["goals_mask"][1, 0] = False
    out = ac.forward(obs)
    dout = {"alpha": rng.standard_normal((B, 3)), "beta": rng.standard_normal((B, 3)),
            "value": rng.standard_normal(B)}
    ac.zero_grad()
    dinputs = ac.backward(dout)
    arrays = {}
    arrays.update({f"obs/{k}": v for k, v in obs.items()})
    arrays.update({f"params/{k}": v.copy() for k, v in ac.params.items()})
    arrays.update({f"out/{k}": v for k, v in out.items()})
    arrays.update({f"dout/{k}": v for k, v in dout.items()})
    arrays.update({f"dinputs/{k}": v for k, v in dinputs.items()})
    arrays.update({f"grads/{k}": v.copy() for k, v in ac.grads.items()})
    arrays["spec"] = np.frombuffer(json.dumps({"class": "ActorCritic", **AC_SPEC}).encode(), np.uint8)
    return arrays


CASES = {"gee.npz": gee_case, "actor_critic.npz": actor_critic_case}


def main() -> int:
    for name, make in CASES.items():
        path = HERE / name
        np.savez(path, **make())
        print(f"wrote {path.relative_to(HERE.parents[1])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
