"""The hub (comms/hub.py): API, expiry, tokens, bad input, restarts, a killed robot.

Loopback addresses only. Expiry tests use a 0.5 s time-out, the others 5 s; every
wait is bounded, so the file runs in a few seconds.
"""

import math
import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import threading
import time

import grpc
import numpy as np
import pytest

from comms import HubClient, HubError, HubServer, HubUnavailable, hub_pb2, hub_pb2_grpc

ROOT = pathlib.Path(__file__).resolve().parents[1]
Code = grpc.StatusCode


def make_hub(timeout_s):
    return HubServer("127.0.0.1:0", state_dim=3, timeout_s=timeout_s, max_message_bytes=4096).start()


@pytest.fixture
def hub():
    """A hub whose entries live 5 s: nothing expires unless a test waits for it."""
    server = make_hub(5.0)
    yield server
    server.stop()


@pytest.fixture
def short_hub():
    """A hub with a 0.5 s time-out, for the expiry tests."""
    server = make_hub(0.5)
    yield server
    server.stop()


def addr(server):
    return f"127.0.0.1:{server.port}"


def wait_until(predicate, timeout_s, step_s=0.02):
    """Poll predicate() until it is true or timeout_s passes; return its last value."""
    t_end = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value or time.monotonic() > t_end:
            return value
        time.sleep(step_s)


# ---- the API of docs/api.md (comms) -----------------------------------------

def test_publish_and_fetch_see_the_others_but_not_oneself(hub):
    with HubClient(addr(hub), 1) as a, HubClient(addr(hub), 2) as b, HubClient(addr(hub), 3) as c:
        assert a.publish([1.0, 2.0, 3.0], stamp=10.0)
        assert b.publish(np.array([4.0, 5.0, 6.0]), stamp=11.0)
        others = c.fetch()
        assert sorted(others) == [1, 2]
        state, stamp = others[1]
        np.testing.assert_array_equal(state, [1.0, 2.0, 3.0])
        assert state.dtype == np.float64 and state.shape == (3,) and stamp == 10.0
        assert sorted(a.fetch()) == [2]            # c never published: not a neighbour yet
        assert a.fetch_states()[2].sequence == 1
        assert b.publish([7.0, 8.0, 9.0])
        full = c.fetch_states()[2]
        np.testing.assert_array_equal(full.state, [7.0, 8.0, 9.0])
        assert full.sequence == 2 and 0 <= full.age_s < 5.0
        assert a.hub_id == hub.hub_id and a.state_dim == 3 and a.timeout_s == 5.0


def test_default_server_fixes_state_dim_at_first_publish():
    with HubServer("127.0.0.1:0") as server:
        assert server.state_dim is None
        with HubClient(addr(server), 5) as a, HubClient(addr(server), 6) as b:
            assert a.state_dim == 0
            a.publish(np.zeros(4))
            assert server.state_dim == 4
            with pytest.raises(HubError) as err:
                b.publish(np.zeros(5))
            assert err.value.code == Code.INVALID_ARGUMENT and "state_dim is 4" in err.value.details


def test_clean_leave_removes_the_robot_at_once(hub):
    a, b = HubClient(addr(hub), 1), HubClient(addr(hub), 2)
    a.publish([0.0, 0.0, 0.0])
    b.publish([1.0, 1.0, 1.0])
    assert sorted(a.fetch()) == [2]
    b.close()
    assert a.fetch() == {}
    assert hub.robot_ids() == [1]
    b.close()                                       # idempotent
    with pytest.raises(HubError, match="closed"):
        b.fetch()
    a.close()


def test_silent_robot_expires_and_its_id_becomes_free(short_hub):
    hub = short_hub
    a, b = HubClient(addr(hub), 1), HubClient(addr(hub), 2)
    t_before = time.monotonic()
    b.publish([1.0, 1.0, 1.0])                        # the hub receives it in [t_before, t_after]
    t_after = time.monotonic()
    with pytest.raises(HubError) as err:              # id 2 is live: nobody can take it over
        HubClient(addr(hub), 2)
    assert err.value.code == Code.ALREADY_EXISTS
    gone = wait_until(lambda: (a.publish([0.0, 0.0, 0.0]), 2 not in a.fetch())[1], 3.0)
    t_gone = time.monotonic()
    assert gone
    assert t_gone >= t_before + 0.5                   # not before the time-out ...
    assert t_gone <= t_after + 0.5 + 0.5              # ... and soon after it (polling slack)
    c = HubClient(addr(hub), 2)                            # free again
    # b comes back: id 2 now belongs to c, so b's old token no longer writes it
    with pytest.raises(HubError) as err:
        b.publish([2.0, 2.0, 2.0])
    assert err.value.code == Code.PERMISSION_DENIED
    for client in (a, b, c):
        client.close()


def test_fetch_only_robot_resubscribes_transparently(short_hub):
    hub = short_hub
    a, b = HubClient(addr(hub), 1), HubClient(addr(hub), 2)
    time.sleep(0.6)                                  # a's subscription expires (no publish)
    b.publish([1.0, 2.0, 3.0])
    assert sorted(a.fetch()) == [2] and a.n_subscribes == 2
    a.close(), b.close()


def test_older_sequence_does_not_replace_a_newer_one(hub):
    stub = hub_pb2_grpc.HubStub(grpc.insecure_channel(addr(hub)))
    tok = stub.Subscribe(hub_pb2.SubscribeRequest(robot_id=9), timeout=1).token
    pub = lambda seq, v: stub.Publish(hub_pb2.PublishRequest(  # noqa: E731
        robot_id=9, token=tok, sequence=seq, stamp=1.0, state=[v] * 3), timeout=1).accepted
    assert pub(5, 5.0) and not pub(3, 3.0) and not pub(5, 6.0) and pub(6, 6.0)
    with HubClient(addr(hub), 1) as a:
        s = a.fetch_states()[9]
        assert s.sequence == 6 and s.state[0] == 6.0


def test_client_checks_its_input_before_sending(hub):
    with HubClient(addr(hub), 1) as a:
        for bad, word in [(np.zeros((1, 3)), "1-D"), ([], "1-D"), ([1.0, 2.0], "length 3"),
                          ([0.0, math.nan, 0.0], "finite"), ([math.inf, 0.0, 0.0], "finite")]:
            with pytest.raises(ValueError, match="state_vector") as err:
                a.publish(bad)
            assert word in str(err.value)
        with pytest.raises(ValueError, match="stamp"):
            a.publish([0.0, 0.0, 0.0], stamp=math.nan)
        assert a.sequence == 0                       # nothing was sent
    for bad in (-1, 2**32, 1.5, True):
        with pytest.raises(ValueError, match="robot_id"):
            HubClient(addr(hub), bad, subscribe=False)
    with pytest.raises(ValueError, match="deadline_s"):
        HubClient(addr(hub), 1, deadline_s=0, subscribe=False)
    with pytest.raises(ValueError, match="address"):
        HubClient("no-port", 1, subscribe=False)


def test_server_checks_its_configuration():
    with pytest.raises(ValueError, match="not loopback"):
        HubServer("0.0.0.0:0")
    for kwargs, name in [({"state_dim": 0}, "state_dim"), ({"timeout_s": 0}, "timeout_s"),
                         ({"timeout_s": math.inf}, "timeout_s"),
                         ({"max_message_bytes": 0}, "max_message_bytes"),
                         ({"max_robots": 0}, "max_robots")]:
        with pytest.raises(ValueError, match=name):
            HubServer("127.0.0.1:0", **kwargs)
    with HubServer("127.0.0.1:0") as first:
        with pytest.raises(RuntimeError, match="starts once"):
            first.start()
        with pytest.raises(OSError, match="in use"):  # no silent port sharing (SO_REUSEPORT off)
            HubServer(f"127.0.0.1:{first.port}").start()


def test_hub_full_is_resource_exhausted():
    with HubServer("127.0.0.1:0", max_robots=2) as server:
        a, b = HubClient(addr(server), 1), HubClient(addr(server), 2)
        with pytest.raises(HubError) as err:
            HubClient(addr(server), 3)
        assert err.value.code == Code.RESOURCE_EXHAUSTED and "max_robots" in err.value.details
        a.close(), b.close()


# ---- bad input straight to the server: status codes, nothing else changes ---

def test_bad_requests_get_proper_status_and_change_nothing(hub):
    channel = grpc.insecure_channel(addr(hub))
    stub = hub_pb2_grpc.HubStub(channel)
    a, b = HubClient(addr(hub), 1), HubClient(addr(hub), 2)
    a.publish([1.0, 2.0, 3.0], stamp=5.0)
    b.publish([4.0, 5.0, 6.0], stamp=6.0)
    observer = HubClient(addr(hub), 3)

    def snapshot():
        return {rid: (s.sequence, s.stamp, s.state.tolist()) for rid, s in observer.fetch_states().items()}

    before = snapshot()
    assert sorted(before) == [1, 2]
    good = dict(robot_id=1, token=a._token, sequence=100, stamp=7.0)

    def publish(**change):
        return stub.Publish(hub_pb2.PublishRequest(**{**good, "state": [0.0] * 3, **change}), timeout=1)

    cases = [
        (lambda: publish(robot_id=77), Code.NOT_FOUND, "robot_id 77 is not subscribed"),
        (lambda: stub.Publish(hub_pb2.PublishRequest(), timeout=1), Code.NOT_FOUND, "robot_id 0"),
        (lambda: stub.Fetch(hub_pb2.FetchRequest(robot_id=77, token=a._token), timeout=1),
         Code.NOT_FOUND, "not subscribed"),
        (lambda: publish(token=b._token), Code.PERMISSION_DENIED, "does not belong to robot_id 1"),
        (lambda: publish(token=b""), Code.PERMISSION_DENIED, "does not belong"),
        (lambda: stub.Fetch(hub_pb2.FetchRequest(robot_id=2, token=a._token), timeout=1),
         Code.PERMISSION_DENIED, "does not belong to robot_id 2"),
        (lambda: stub.Unsubscribe(hub_pb2.UnsubscribeRequest(robot_id=2, token=a._token), timeout=1),
         Code.PERMISSION_DENIED, "does not belong"),
        (lambda: publish(state=[0.0] * 2), Code.INVALID_ARGUMENT,
         "state has 2 values; this hub's state_dim is 3"),
        (lambda: publish(state=[]), Code.INVALID_ARGUMENT, "state has 0 values"),
        (lambda: publish(state=[0.0, math.nan, 0.0]), Code.INVALID_ARGUMENT, "state[1] is nan"),
        (lambda: publish(state=[0.0, 0.0, -math.inf]), Code.INVALID_ARGUMENT, "state[2] is -inf"),
        (lambda: publish(stamp=math.inf), Code.INVALID_ARGUMENT, "stamp is inf"),
        (lambda: publish(state=[0.0] * 1000), Code.RESOURCE_EXHAUSTED, "larger than max"),
        (lambda: stub.Subscribe(hub_pb2.SubscribeRequest(robot_id=2), timeout=1),
         Code.ALREADY_EXISTS, "robot_id 2 is live"),
    ]
    for method in ("Subscribe", "Publish", "Fetch", "Unsubscribe"):
        raw = channel.unary_unary(f"/multientity.hub.Hub/{method}")   # identity (de)serializers
        for garbage in (b"\xff" * 12, b"\x0a\xff\xff\xff\xff\xff", b"\x2a\x05\x00"):
            cases.append((lambda raw=raw, g=garbage: raw(g, timeout=1), Code.INTERNAL, "deserializ"))
    for call, code, words in cases:
        with pytest.raises(grpc.RpcError) as err:
            call()
        assert err.value.code() == code, (words, err.value.details())
        assert words in err.value.details()
        assert snapshot() == before, words               # no other entry changed
    assert hub.robot_ids() == [1, 2, 3]
    # the server is still up and the rightful owners still write
    assert a.publish([9.0, 9.0, 9.0]) and snapshot()[1][2] == [9.0, 9.0, 9.0]
    assert hub.counts["rejected"] >= 12
    # The client turns the codes into exceptions carrying them
    with pytest.raises(HubError) as err:
        HubClient(addr(hub), 2)
    assert err.value.code == Code.ALREADY_EXISTS and "robot_id 2" in str(err.value)
    for client in (a, b, observer):
        client.close()
    channel.close()


# ---- restarts and unreachable hubs -------------------------------------------

def test_client_reconnects_after_a_hub_restart_on_the_same_port():
    server = HubServer("127.0.0.1:0", timeout_s=1.0).start()
    port, first_id = server.port, server.hub_id
    a = HubClient(f"127.0.0.1:{port}", 1, deadline_s=0.5)
    b = HubClient(f"127.0.0.1:{port}", 2, deadline_s=0.5)
    a.publish([1.0]), b.publish([2.0])
    server.stop()
    with pytest.raises(HubUnavailable):
        a.publish([1.5])
    with pytest.raises(ConnectionError):              # HubUnavailable is a ConnectionError
        b.fetch()
    server = HubServer(f"127.0.0.1:{port}", timeout_s=1.0).start()
    try:
        def publish_ok(client, value):
            try:
                return client.publish([value])
            except HubUnavailable:
                return False
        assert wait_until(lambda: publish_ok(a, 3.0), 5.0), "a did not reconnect within 5 s"
        assert wait_until(lambda: publish_ok(b, 4.0), 5.0), "b did not reconnect within 5 s"
        assert a.hub_id == b.hub_id == server.hub_id != first_id
        assert a.n_subscribes == 2 and b.n_subscribes == 2
        others = a.fetch_states()
        assert sorted(others) == [2] and others[2].state[0] == 4.0
        assert others[2].sequence > 1                 # the robot's own sequence goes on
        a.close(), b.close()
    finally:
        server.stop()


def test_unreachable_hub_fails_within_the_deadline():
    with HubServer("127.0.0.1:0") as probe:
        port = probe.port                            # a port that nobody serves afterwards
    t0 = time.monotonic()
    with pytest.raises(HubUnavailable, match="did not answer Subscribe within 0.3 s"):
        HubClient(f"127.0.0.1:{port}", 1, deadline_s=0.3)
    assert time.monotonic() - t0 < 2.0


# ---- a robot killed mid-run -------------------------------------------------

ROBOT = textwrap.dedent("""
    import sys, time
    from comms import HubClient
    hub = HubClient(sys.argv[1], robot_id=int(sys.argv[2]))
    print("subscribed", flush=True)
    k = 0
    while True:                      # publish at 50 Hz until killed
        k += 1
        hub.publish([float(k), 0.0, 0.0])
        time.sleep(0.02)
""")


def test_killed_robot_disappears_and_the_others_keep_going(short_hub):
    hub = short_hub
    proc = subprocess.Popen([sys.executable, "-c", ROBOT, addr(hub), "7"], cwd=ROOT,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "subscribed", proc.stderr.read()
        a, b = HubClient(addr(hub), 1), HubClient(addr(hub), 2)
        seen = {1: [], 2: []}
        stop, errors = threading.Event(), []

        def robot(client, other):
            k = 0
            try:
                while not stop.is_set():
                    k += 1
                    client.publish([float(k), 1.0, 1.0])
                    seen[client.robot_id].append((time.monotonic(), set(client.fetch())))
                    time.sleep(0.02)
            except Exception as err:  # pragma: no cover - reported below
                errors.append(err)

        threads = [threading.Thread(target=robot, args=(a, 2)), threading.Thread(target=robot, args=(b, 1))]
        for t in threads:
            t.start()
        assert wait_until(lambda: all(s and s[-1][1] == {7, 3 - rid} for rid, s in seen.items()), 3.0)
        proc.send_signal(signal.SIGKILL)
        proc.wait(5)
        t_kill = time.monotonic()
        assert wait_until(lambda: all(s[-1][0] > t_kill and 7 not in s[-1][1] for s in seen.values()), 3.0)
        time.sleep(0.1)
        stop.set()
        for t in threads:
            t.join(5)
        assert not errors, errors
        for rid, s in seen.items():
            gone = [t for t, ids in s if t > t_kill and 7 not in ids]
            assert gone and gone[0] - t_kill <= hub.timeout_s + 0.3    # time-out + slack
            after = [ids for t, ids in s if t >= gone[0]]
            assert all(ids == {3 - rid} for ids in after)              # gone for good, partner stays
        assert 7 not in hub.robot_ids()
        a.close(), b.close()
    finally:
        proc.kill()
        proc.wait(5)
        proc.stdout.close(), proc.stderr.close()


def test_server_state_is_consistent_under_concurrent_clients(hub):
    # Eight threads hammer publish/fetch on one hub; every fetched entry must be
    # one robot's own, whole vector (a torn or mixed write would show here).
    clients = [HubClient(addr(hub), i) for i in range(8)]
    errors = []

    def work(c):
        try:
            for k in range(1, 41):
                c.publish([float(c.robot_id), float(k), float(c.robot_id * 1000 + k)])
                for rid, (state, _) in c.fetch().items():
                    assert state[0] == rid and state[2] == rid * 1000 + state[1]
        except Exception as err:  # pragma: no cover - reported below
            errors.append(err)

    threads = [threading.Thread(target=work, args=(c,)) for c in clients]
    for t in threads:
        t.start()
    for t in threads:
        t.join(20)
    assert not errors, errors
    final = clients[0].fetch_states()
    assert sorted(final) == list(range(1, 8)) and all(s.sequence == 40 for s in final.values())
    for c in clients:
        c.close()
