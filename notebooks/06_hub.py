# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 06 — Robots talking: the gRPC hub
#
# A decentralized policy runs on every robot, but each robot's GEE needs the
# *other* robots' states. In the paper's hardware experiments these travel
# through a small gRPC server (appendix "gRPC communication framework"): the
# server keeps the **latest message of every robot id**; every robot's client
# subscribes once, then keeps *publishing* its own state and *fetching* the
# others'.
#
# This project's hub is `comms/hub.py` (server and client in one file) and its
# wire contract is `comms/hub.proto`. In this notebook you
# 1. start a hub and three robots on loopback, and watch what each one sees,
# 2. turn fetched states into the GEE's input — a padded entity array and a
#    mask in the ego robot's body frame (the exercise),
# 3. let one robot vanish and another leave, and watch the neighbour sets
#    (and masks) shrink, while the others carry on,
# 4. see how the hub refuses bad input and survives a restart.

# %%
import os
import time

import grpc
import numpy as np

from comms import HubClient, HubServer, HubUnavailable, hub_pb2, hub_pb2_grpc
from gee import GlobalEntityEncoder

CI = os.environ.get("MULTIENTITY_CI") == "1"
DEADLINE_S = 10.0 if CI else 1.0      # per call; CI machines may be busy


def check(name, ok, detail=""):
    """Raise AssertionError naming `name` (and `detail`) unless `ok`."""
    if not ok:
        raise AssertionError(f"{name}{': ' + detail if detail else ''}")

# %% [markdown]
# ## 1. A hub and three robots
#
# The team agrees on a state vector; here every robot publishes its
# **world-frame** pose and velocity, `[x, y, yaw, vx, vy]` (m, m, rad, m/s,
# m/s), so `state_dim = 5` for this hub. The hub drops a robot whose entry
# has not been refreshed for `timeout_s` seconds.
#
# `HubServer("127.0.0.1:0")` binds a free loopback port; the constructor of
# `HubClient` subscribes, which hands the robot a secret token: only that
# robot can write its own entry.

# %%
server = HubServer("127.0.0.1:0", state_dim=5, timeout_s=0.5).start()
address = f"127.0.0.1:{server.port}"
print("hub at", address)

world_states = {                      # robot id -> [x, y, yaw, vx, vy], world frame
    1: np.array([0.0, 0.0, 0.0, 1.0, 0.0]),
    2: np.array([2.0, 1.0, np.pi / 2, 0.0, 0.5]),
    3: np.array([-1.0, 3.0, np.pi, -0.5, 0.0]),
}
robots = {rid: HubClient(address, robot_id=rid, deadline_s=DEADLINE_S) for rid in world_states}
for rid, client in robots.items():
    client.publish(world_states[rid])
for rid, client in robots.items():
    others = client.fetch()           # {robot_id: (state (5,), stamp in s)}
    print(f"robot {rid} sees {sorted(others)}")

# %% [markdown]
# Every robot sees every *other* robot, never itself. The stamp is the
# publisher's clock when it measured the state; `fetch_states()` also gives
# the sequence number and the entry's age on the hub's clock:

# %%
for rid, s in robots[1].fetch_states().items():
    print(rid, s.state, f"sequence {s.sequence}, age {1e3 * s.age_s:.1f} ms")

# %% [markdown]
# ## 2. From fetched states to the GEE's input
#
# The GEE of the neighbour category takes an array `x` of shape `(K, d)`
# padded to `K` rows and a mask `(K,)` (True = a real neighbour), **in the ego
# robot's body frame** (x forward, y left). For ego pose $(p_e, \psi_e)$ and a
# neighbour $j$ with $(p_j, \psi_j, v_j)$ in the world frame, with
# $R(\psi) = \begin{pmatrix}\cos\psi & -\sin\psi\\ \sin\psi & \cos\psi\end{pmatrix}$:
#
# $$ \Delta p^{b} = R(\psi_e)^\top (p_j - p_e), \qquad
#    (\cos \Delta\psi, \sin \Delta\psi) \text{ with } \Delta\psi = \psi_j - \psi_e, \qquad
#    v^{b} = R(\psi_e)^\top v_j , $$
#
# so each neighbour is the row $[\Delta p^b_x, \Delta p^b_y, \cos\Delta\psi,
# \sin\Delta\psi, v^b_x, v^b_y]$ ($d = 6$). Rows are filled in increasing
# robot id (any order would do: the GEE is permutation invariant), padding
# rows are zero with mask False. More neighbours than `K` is an error.
#
# **Exercise.** Implement `neighbours_to_entities`.

# %%
ENTITY_DIM = 6


def neighbours_to_entities(ego_state, fetched, max_neighbours):
    """Fetched neighbour states -> the GEE's padded input, in the ego body frame.

    ego_state : (5,) [x, y, yaw, vx, vy] of the ego robot, world frame (m, rad, m/s).
    fetched : {robot_id: (state (5,), stamp)} as returned by HubClient.fetch().
    max_neighbours : K, rows of the padded array.
    Returns x (K, 6) [dx, dy, cos dyaw, sin dyaw, vx, vy] in the ego body frame
    (m, -, -, m/s), mask (K,) bool, ids: list of the robot ids of the real rows.
    """
    # BEGIN SOLUTION
    if len(fetched) > max_neighbours:
        raise ValueError(f"max_neighbours: {len(fetched)} neighbours do not fit in {max_neighbours} rows")
    x = np.zeros((max_neighbours, ENTITY_DIM))
    mask = np.zeros(max_neighbours, dtype=bool)
    ids = sorted(fetched)
    c, s = np.cos(ego_state[2]), np.sin(ego_state[2])
    rot_t = np.array([[c, s], [-s, c]])                 # R(yaw_e)^T: world -> ego body
    for k, rid in enumerate(ids):
        other = np.asarray(fetched[rid][0], dtype=np.float64)
        dyaw = other[2] - ego_state[2]
        x[k, 0:2] = rot_t @ (other[0:2] - ego_state[0:2])
        x[k, 2:4] = np.cos(dyaw), np.sin(dyaw)
        x[k, 4:6] = rot_t @ other[3:5]
        mask[k] = True
    return x, mask, ids
    # END SOLUTION


# %% [markdown]
# The check: a case worked by hand. The ego stands at (1, 2) facing +y
# (yaw = π/2). A neighbour at (1, 3) facing −x and moving along +y is 1 m
# straight **ahead**, turned +90° relative to the ego, and moving **forward**
# in the ego's frame; one at (0, 2) is 1 m to the **left**.

# %%
what = "exercise (neighbours_to_entities): "
ego = np.array([1.0, 2.0, np.pi / 2, 0.0, 0.0])
fake = {8: (np.array([0.0, 2.0, np.pi / 2, 0.0, 0.0]), 0.0),
        4: (np.array([1.0, 3.0, np.pi, 0.0, 1.0]), 0.0)}
x, mask, ids = neighbours_to_entities(ego, fake, max_neighbours=4)
check(what + "x has shape (4, 6)", np.shape(x) == (4, ENTITY_DIM), f"got {np.shape(x)}")
check(what + "mask has shape (4,) and dtype bool", np.shape(mask) == (4,) and np.asarray(mask).dtype == bool,
      f"got {np.shape(mask)} {np.asarray(mask).dtype}")
check(what + "ids in increasing robot id", ids == [4, 8], f"got {ids}")
check(what + "mask", mask.tolist() == [True, True, False, False], f"got {mask.tolist()}")
np.testing.assert_allclose(x[0], [1.0, 0.0, 0.0, 1.0, 1.0, 0.0], atol=1e-12,
                           err_msg=what + "x[0], robot 4: 1 m ahead, turned +90 deg, moving forward")
np.testing.assert_allclose(x[1], [0.0, 1.0, 1.0, 0.0, 0.0, 0.0], atol=1e-12,
                           err_msg=what + "x[1], robot 8: 1 m to the left, same heading, standing")
check(what + "x[2:], the padding rows, must be zero", not x[2:].any())
x0, mask0, ids0 = neighbours_to_entities(ego, {}, max_neighbours=3)            # alone: legal
check(what + "no neighbours gives x (3, 6) of zeros, an all-False mask and no ids",
      x0.shape == (3, ENTITY_DIM) and not x0.any() and not mask0.any() and ids0 == [])
try:
    neighbours_to_entities(ego, fake, max_neighbours=1)
    raise AssertionError(what + "more neighbours than rows must raise ValueError")
except ValueError as err:
    check(what + "the ValueError for too many neighbours names max_neighbours", "max_neighbours" in str(err),
          f"got {err!r}")
# Distances and relative speeds do not depend on the world frame: rotate and
# shift the whole scene and the body-frame rows stay the same.
a, t = 0.7, np.array([5.0, -3.0])
ra = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
move = lambda s: np.r_[ra @ s[:2] + t, s[2] + a, ra @ s[3:5]]  # noqa: E731
x_moved, _, _ = neighbours_to_entities(move(ego), {k: (move(v[0]), 0.0) for k, v in fake.items()}, 4)
np.testing.assert_allclose(x_moved, x, atol=1e-12,
                           err_msg=what + "x of the rotated and shifted scene (must equal x)")
print("neighbours_to_entities: all checks passed")

# %% [markdown]
# What robot 1's policy would get from the live hub, and the GEE's output for
# it (a fresh, untrained encoder: only the shapes and the masking matter here):

# %%
K = 4
encoder = GlobalEntityEncoder(in_dim=ENTITY_DIM, seed=0)
x, mask, ids = neighbours_to_entities(world_states[1], robots[1].fetch(), K)
print("neighbour ids", ids, "mask", mask.astype(int))
print(np.round(x[mask], 3))
g = encoder.forward(x[None], mask[None])           # (1, 16)
print("GEE output", g.shape)

# %% [markdown]
# ## 3. A robot vanishes, another leaves
#
# Robots 1–3 run a 20 Hz loop (publish own state, fetch the others). At
# 0.3 s robot 3 **vanishes** — it simply stops publishing, as a robot whose
# process crashed or whose Wi-Fi dropped. The hub expires its entry after
# `timeout_s = 0.5` s, so it drops out of the others' neighbour sets (and their
# masks) by itself; nobody has to tell the others. Later robot 2 **leaves
# cleanly** with `close()`, which removes its entry at once.

# %%
period, t_vanish, t_leave, t_end = 0.05, 0.3, 1.2, 1.5
# The hub stamps a publish somewhere inside its call and checks expiry somewhere
# inside a fetch call, so we keep each call's start and end time (s since t0):
# log rows are (loop t, fetch start, fetch end, robot 1's neighbour ids, mask count).
log = []
t0 = time.monotonic()
left, last_publish = False, {}                    # robot id -> (call start, call end) of its last publish
while (t := time.monotonic() - t0) < t_end:
    active = [1] if left else [1, 2] if t >= t_vanish else [1, 2, 3]
    for rid in active:
        world_states[rid][0] += world_states[rid][3] * period     # move a little
        p_start = time.monotonic() - t0
        robots[rid].publish(world_states[rid])
        last_publish[rid] = (p_start, time.monotonic() - t0)
    if t >= t_leave and not left:
        robots[2].close()                         # clean leave
        left = True
    f_start = time.monotonic() - t0
    x, mask, ids = neighbours_to_entities(world_states[1], robots[1].fetch(), K)
    log.append((t, f_start, time.monotonic() - t0, ids, int(mask.sum())))
    time.sleep(max(0.0, period - (time.monotonic() - t0 - t)))

previous = None
for t, _, _, ids, n in log:
    if ids != previous:
        print(f"t = {t:5.2f} s  robot 1 sees {ids}  (mask has {n} True)")
        previous = ids
gone = next(i for i, row in enumerate(log) if row[0] > t_vanish and 3 not in row[3])
p_start, p_end = last_publish[3]
print(f"robot 3 last published at {p_end:.2f} s and was gone from robot 1's set "
      f"{log[gone][2] - p_end:.2f} s later (hub time-out {server.timeout_s} s, loop period {period} s)")
check("hub: robot 1 ends up alone", 3 not in log[-1][3] and 2 not in log[-1][3] and log[-1][4] == 0,
      f"it sees {log[-1][3]}")
# Exact bounds, whatever the machine's load: the fetch that no longer saw robot 3
# ended more than timeout_s after its last publish began, and the fetch before it,
# which still saw robot 3, began at most timeout_s after that publish ended.
check("hub: robot 3 is not dropped before the time-out", log[gone][2] - p_start > server.timeout_s,
      f"gone from a fetch that ended {log[gone][2] - p_start:.3f} s after its last publish began")
check("hub: robot 3 is dropped once the time-out has passed",
      3 in log[gone - 1][3] and log[gone - 1][1] - p_end <= server.timeout_s,
      f"the fetch before began {log[gone - 1][1] - p_end:.3f} s after its last publish ended "
      f"and saw {log[gone - 1][3]}")

# %% [markdown]
# Robot 1 is alone now: its neighbour mask is all False, which the GEE
# pools to the zero vector — a legal input, not an error. The policy keeps
# running with whatever neighbours are live.

# %%
print("GEE output when alone:", encoder.forward(x[None], mask[None])[0, :4], "...")

# %% [markdown]
# ## 4. Bad input and a restart
#
# The hub checks every message and answers with a gRPC status code and a
# message; a bad call never changes another robot's entry. The client checks
# its own input first (a `ValueError` naming the argument); to see the
# server's answer we talk to it with the generated stub directly.

# %%
try:
    robots[1].publish([0.0, np.nan, 0.0, 0.0, 0.0])
except ValueError as err:
    print("client:", err)

stub = hub_pb2_grpc.HubStub(grpc.insecure_channel(address))
robot4 = HubClient(address, robot_id=4, deadline_s=DEADLINE_S)
robot4.publish(np.zeros(5))
for label, request in [
        ("robot 4 writing with robot 1's token",
         hub_pb2.PublishRequest(robot_id=4, token=robots[1]._token, sequence=99, state=[1.0] * 5)),
        ("a 3-value state", hub_pb2.PublishRequest(robot_id=1, token=robots[1]._token, sequence=99,
                                                   state=[1.0] * 3)),
        ("an unknown robot id", hub_pb2.PublishRequest(robot_id=42, sequence=1, state=[1.0] * 5))]:
    try:
        stub.Publish(request, timeout=1.0)
    except grpc.RpcError as err:
        print(f"{label:38s} -> {err.code().name}: {err.details()}")
print("robot 4's entry is untouched:", robots[1].fetch_states()[4].state)

# %% [markdown]
# A restart: the hub process goes away and a new one comes up on the same
# port. While it is down, calls fail fast with `HubUnavailable` (a robot's
# control loop must not stall on the network); as soon as it is back, the
# client notices that the new hub does not know it and subscribes again by
# itself.

# %%
port = server.port
server.stop()
try:
    robots[1].publish(world_states[1])
except HubUnavailable as err:
    print("while down:", type(err).__name__)
server = HubServer(f"127.0.0.1:{port}", state_dim=5, timeout_s=0.5).start()
for attempt in range(100):
    try:
        robots[1].publish(world_states[1])
        robot4.publish(np.ones(5))
        break
    except HubUnavailable:
        time.sleep(0.05)
print(f"back after {attempt} retries; robot 1 subscribed {robots[1].n_subscribes} times; "
      f"it sees {sorted(robots[1].fetch())}")
check("hub: after the restart robot 1 sees robot 4", sorted(robots[1].fetch()) == [4])

# %%
for client in (robots[1], robots[3], robot4):
    client.close()
server.stop()
print("done")
