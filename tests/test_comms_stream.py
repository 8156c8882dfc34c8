"""The hub's streaming path: HubClient.exchange over the Hub.Exchange stream.

Data, bad input on a stream (a clear status, nothing else changes, other
robots' streams go on), deadlines, the stream limit, restarts and a killed
robot. Loopback only; every wait is bounded. The load test of the stream
(20 robots x 20 Hz, no lost update, a restart) is tests/test_comms_load.py,
which runs for both paths.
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


def make_hub(timeout_s, **options):
    return HubServer("127.0.0.1:0", state_dim=3, timeout_s=timeout_s, max_message_bytes=4096,
                     **options).start()


# Entries that must not expire live 60 s: on a starved machine one call can
# take 50 ms, and a test's hundred calls then outlast a 5 s time-out.
LONG_S = 60.0


@pytest.fixture
def hub():
    """Nothing expires unless a test waits for it."""
    server = make_hub(LONG_S)
    yield server
    server.stop()


@pytest.fixture
def short_hub():
    """A 0.5 s time-out, for the expiry tests."""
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


def stops(server, timeout_s=10.0):
    """Stop ``server`` on a daemon thread; False if it is still stopping after timeout_s."""
    stopper = threading.Thread(target=server.stop, daemon=True)
    stopper.start()
    stopper.join(timeout_s)
    return not stopper.is_alive()


def raw_stream(call, messages, timeout_s=2.0):
    """Send ``messages`` on one new stream of ``call``; return (replies, status code, details)."""
    replies = []
    try:
        for reply in call(iter(messages), timeout=timeout_s):
            replies.append(reply)
    except grpc.RpcError as err:
        return replies, err.code(), err.details()
    return replies, Code.OK, ""


# ---- data ---------------------------------------------------------------------

def test_exchange_publishes_and_returns_the_others_latest(hub):
    with HubClient(addr(hub), 1) as a, HubClient(addr(hub), 2) as b, HubClient(addr(hub), 3) as c:
        assert a.exchange([1.0, 2.0, 3.0], stamp=10.0) == {}        # nobody else published yet
        others = b.exchange(np.array([4.0, 5.0, 6.0]), stamp=11.0)
        assert sorted(others) == [1]
        s = others[1]
        np.testing.assert_array_equal(s.state, [1.0, 2.0, 3.0])
        assert s.state.dtype == np.float64 and s.state.shape == (3,)
        assert s.sequence == 1 and s.stamp == 10.0 and 0 <= s.age_s < LONG_S
        assert sorted(c.exchange([7.0, 8.0, 9.0])) == [1, 2]
        # exchange and publish share one sequence; the reply is read after storing
        assert a.publish([1.5, 0.0, 0.0]) and a.sequence == 2
        got = a.exchange([2.5, 0.0, 0.0])
        assert a.sequence == 3 and sorted(got) == [2, 3]
        np.testing.assert_array_equal(got[3].state, [7.0, 8.0, 9.0])
        assert {k: (v.sequence, v.state.tolist()) for k, v in got.items()} == \
            {k: (v.sequence, v.state.tolist()) for k, v in a.fetch_states().items()}
        assert b.fetch_states()[1].sequence == 3 and b.fetch()[1][0][0] == 2.5
        assert a.hub_id == hub.hub_id and a.state_dim == 3
        # one stream per client, reused by every exchange
        for _ in range(5):
            a.exchange([0.0, 0.0, 0.0])
        assert hub.open_streams == 3
        assert hub.counts["exchange"] == 9
    assert wait_until(lambda: hub.open_streams == 0, 5.0), "closing a client ends its stream"


def test_unary_exchange_gives_the_same_answer_as_the_stream(hub):
    with HubClient(addr(hub), 1) as a, HubClient(addr(hub), 2, stream=False) as b:
        a.exchange([1.0, 1.0, 1.0], stamp=3.0)
        got = b.exchange([2.0, 2.0, 2.0], stamp=4.0)           # a Publish then a Fetch
        assert sorted(got) == [1] and got[1].stamp == 3.0 and got[1].state.tolist() == [1.0] * 3
        assert a.exchange([1.0, 1.0, 1.0])[2].stamp == 4.0
        assert hub.open_streams == 1 and b.sequence == 1


def test_default_server_fixes_state_dim_at_the_first_exchange():
    with HubServer("127.0.0.1:0") as server:
        with HubClient(addr(server), 5) as a, HubClient(addr(server), 6) as b:
            assert a.state_dim == 0
            a.exchange(np.zeros(4))
            assert server.state_dim == 4 and a.state_dim == 4
            with pytest.raises(HubError) as err:
                b.exchange(np.zeros(5))
            assert err.value.code == Code.INVALID_ARGUMENT and "state_dim is 4" in err.value.details
            assert sorted(b.exchange(np.ones(4))) == [5]         # b's next stream works


def test_threads_sharing_a_streaming_client_each_get_their_own_reply(hub):
    with HubClient(addr(hub), 1) as shared, HubClient(addr(hub), 2) as other:
        other.exchange([2.0, 0.0, 2000.0])
        errors = []

        def work(k0):
            try:
                for k in range(k0, k0 + 25):
                    got = shared.exchange([1.0, float(k), 1000.0 + k])
                    assert sorted(got) == [2] and got[2].state[0] == 2.0, got
            except Exception as err:  # pragma: no cover - reported below
                errors.append(err)

        threads = [threading.Thread(target=work, args=(100 * i,)) for i in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(30)
        assert not errors, errors
        final = other.exchange([2.0, 0.0, 2000.0])[1]
        assert shared.sequence == final.sequence == 100         # none lost, none repeated
        assert final.state[2] == 1000.0 + final.state[1]          # one whole message
        assert hub.open_streams == 2


# ---- bad input ----------------------------------------------------------------

def test_client_checks_exchange_input_before_sending(hub):
    with HubClient(addr(hub), 1) as a:
        for bad, word in [(np.zeros((1, 3)), "1-D"), ([], "1-D"), ([1.0, 2.0], "length 3"),
                          ([0.0, math.nan, 0.0], "finite"), ([math.inf, 0.0, 0.0], "finite"),
                          (["a", "b", "c"], "")]:
            with pytest.raises(ValueError, match="state_vector|could not convert") as err:
                a.exchange(bad)
            assert word in str(err.value)
        with pytest.raises(ValueError, match="stamp"):
            a.exchange([0.0, 0.0, 0.0], stamp=math.inf)
        assert a.sequence == 0 and hub.open_streams == 0          # nothing was sent


def test_bad_messages_on_a_stream_get_a_status_and_change_nothing():
    hub = make_hub(LONG_S)       # not the fixture: its stop() must not hang the suite if this fails
    try:
        check_bad_messages_on_a_stream(hub)
    finally:
        # gRPC never finishes a streamed call whose bytes failed to parse in its
        # own parser, and stop() then waits forever: it must return.
        assert stops(hub), "hub.stop() hangs after unparsable bytes on a stream"


def check_bad_messages_on_a_stream(hub):
    channel = grpc.insecure_channel(addr(hub))
    stub = hub_pb2_grpc.HubStub(channel)
    a, b = HubClient(addr(hub), 1), HubClient(addr(hub), 2)
    a.exchange([1.0, 2.0, 3.0], stamp=5.0)
    b.exchange([4.0, 5.0, 6.0], stamp=6.0)
    b_stream = b._exchange._call                 # b's open stream must survive everything below
    observer = HubClient(addr(hub), 3)

    def snapshot():
        return {rid: (s.sequence, s.stamp, s.state.tolist()) for rid, s in observer.fetch_states().items()}

    before = snapshot()
    assert sorted(before) == [1, 2]
    good = dict(robot_id=1, token=a._token, sequence=100, stamp=7.0, state=[0.0] * 3)

    def message(**change):
        return hub_pb2.PublishRequest(**{**good, **change})

    cases = [
        ([message(robot_id=77)], Code.NOT_FOUND, "robot_id 77 is not subscribed"),
        ([hub_pb2.PublishRequest()], Code.NOT_FOUND, "robot_id 0"),
        ([message(token=b._token)], Code.PERMISSION_DENIED, "does not belong to robot_id 1"),
        ([message(token=b"")], Code.PERMISSION_DENIED, "does not belong"),
        ([message(state=[0.0] * 2)], Code.INVALID_ARGUMENT, "state has 2 values; this hub's state_dim is 3"),
        ([message(state=[])], Code.INVALID_ARGUMENT, "state has 0 values"),
        ([message(state=[0.0, math.nan, 0.0])], Code.INVALID_ARGUMENT, "state[1] is nan"),
        ([message(state=[0.0, 0.0, -math.inf])], Code.INVALID_ARGUMENT, "state[2] is -inf"),
        ([message(stamp=math.inf)], Code.INVALID_ARGUMENT, "stamp is inf"),
        ([message(state=[0.0] * 1000)], Code.RESOURCE_EXHAUSTED, "larger than max"),
    ]
    call = stub.Exchange
    raw = channel.stream_stream("/multientity.hub.Hub/Exchange")      # identity (de)serializers
    garbage = [b"\xff" * 12, b"\x0a\xff\xff\xff\xff\xff", b"\x2a\x05\x00"]
    rejected = hub.counts["rejected"]
    for messages, code, words in cases + [([g], Code.INTERNAL, "deserializ") for g in garbage]:
        replies, got, details = raw_stream(raw if isinstance(messages[0], bytes) else call, messages)
        assert (got, replies) == (code, []), (words, got, details)
        assert words in details, (words, details)
        assert snapshot() == before, words                         # no entry changed ...
        assert sorted(b.exchange([4.0, 5.0, 6.0], stamp=6.0)) == [1], words      # ... b goes on
        assert b._exchange._call is b_stream, "another robot's bad message broke b's stream"
        before = snapshot()
    assert hub.counts["rejected"] - rejected >= len(cases) - 1 + len(garbage)   # gRPC itself refuses the oversize one
    assert hub.robot_ids() == [1, 2, 3]
    assert wait_until(lambda: hub.open_streams == 2, 5.0), hub.open_streams   # a's and b's
    # the rightful owner still writes, on its own stream
    assert sorted(a.exchange([9.0, 9.0, 9.0])) == [2] and snapshot()[1][2] == [9.0, 9.0, 9.0]
    for client in (a, b, observer):
        client.close()
    channel.close()


def test_a_stream_answers_every_good_message_up_to_the_first_bad_one(hub):
    stub = hub_pb2_grpc.HubStub(grpc.insecure_channel(addr(hub)))
    token = stub.Subscribe(hub_pb2.SubscribeRequest(robot_id=9), timeout=1).token

    def msg(seq, value):
        return hub_pb2.PublishRequest(robot_id=9, token=token, sequence=seq, stamp=1.0, state=[value] * 3)

    # an older or repeated sequence is no error: accepted = False, entry kept, stream goes on
    replies, code, _ = raw_stream(stub.Exchange, [msg(5, 5.0), msg(3, 3.0), msg(5, 6.0), msg(6, 6.0)])
    assert code == Code.OK and [r.accepted for r in replies] == [True, False, False, True]
    assert all(r.hub_id == hub.hub_id for r in replies)
    replies, code, details = raw_stream(stub.Exchange, [msg(7, 7.0), msg(8, math.nan), msg(9, 9.0)])
    assert len(replies) == 1 and code == Code.INVALID_ARGUMENT and "state[0] is nan" in details
    with HubClient(addr(hub), 1) as a:
        s = a.exchange([0.0, 0.0, 0.0])[9]
        assert s.sequence == 7 and s.state.tolist() == [7.0] * 3   # the message after the bad one never ran


def test_refusals_reach_the_client_as_hub_errors(short_hub):
    hub = short_hub
    a, b = HubClient(addr(hub), 1), HubClient(addr(hub), 2)
    b.exchange([2.0, 2.0, 2.0])
    assert wait_until(lambda: 2 not in a.exchange([1.0, 1.0, 1.0]), 3.0)   # b silent: expired
    c = HubClient(addr(hub), 2)                                  # the id is free again: c takes it
    with pytest.raises(HubError) as err:                         # b's token no longer writes id 2
        b.exchange([2.5, 2.5, 2.5])
    assert err.value.code == Code.PERMISSION_DENIED and "robot_id 2" in str(err.value)
    c.exchange([3.0, 3.0, 3.0])
    assert a.exchange([1.0, 1.0, 1.0])[2].state[0] == 3.0
    # a robot that only fetched expires too; its next exchange re-subscribes transparently
    time.sleep(0.6)
    assert sorted(a.exchange([1.0, 1.0, 1.0])) == [] and a.n_subscribes == 2
    for client in (a, b, c):
        client.close()


def test_stream_limit_is_max_robots():
    with make_hub(LONG_S, max_robots=2) as hub:
        a, b = HubClient(addr(hub), 1), HubClient(addr(hub), 2)
        a.exchange([1.0, 1.0, 1.0]), b.exchange([2.0, 2.0, 2.0])
        stub = hub_pb2_grpc.HubStub(grpc.insecure_channel(addr(hub)))
        good = hub_pb2.PublishRequest(robot_id=1, token=a._token, sequence=50, stamp=1.0, state=[0.0] * 3)
        replies, code, details = raw_stream(stub.Exchange, [good])
        assert code == Code.RESOURCE_EXHAUSTED and "max_robots = 2" in details and not replies
        assert sorted(a.exchange([1.0, 1.0, 1.0])) == [2]        # the open streams go on
        a.close()
        assert wait_until(lambda: hub.open_streams == 1, 5.0)
        replies, code, _ = raw_stream(stub.Exchange, [hub_pb2.PublishRequest(
            robot_id=2, token=b._token, sequence=50, stamp=1.0, state=[0.0] * 3)])
        assert code == Code.OK and len(replies) == 1
        b.close()


# ---- deadlines, restarts, a killed robot --------------------------------------------

class StallingHub(HubServer):
    """A hub whose Exchange replies wait while ``stall`` is set (a hub that hangs),
    for at most 10 s, so that a client without a working deadline fails the test
    instead of hanging it."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.stall = threading.Event()

    def Exchange(self, request_iterator, context):
        for reply in super().Exchange(request_iterator, context):
            t_end = time.monotonic() + 10.0
            while self.stall.is_set() and context.is_active() and time.monotonic() < t_end:
                time.sleep(0.01)
            yield reply


def test_a_late_reply_fails_within_the_deadline_and_is_never_taken_for_the_next():
    with StallingHub("127.0.0.1:0", state_dim=3, timeout_s=LONG_S) as hub:
        a = HubClient(addr(hub), 1, deadline_s=1.0)
        b = HubClient(addr(hub), 2)
        b.exchange([1.0, 1.0, 1.0])
        assert a.exchange([0.0, 0.0, 0.0])[2].state[0] == 1.0
        hub.stall.set()
        t0 = time.monotonic()
        with pytest.raises(HubUnavailable, match="did not answer Exchange within 1 s"):
            a.exchange([0.0, 0.0, 0.0])
        assert time.monotonic() - t0 < 5.0                       # bounded, not stuck
        hub.stall.clear()
        b.publish([2.0, 2.0, 2.0])
        # the stale reply (b at 1.0) of the cancelled stream must not come back here
        assert a.exchange([0.0, 0.0, 0.0])[2].state[0] == 2.0
        assert wait_until(lambda: hub.open_streams == 2, 5.0), hub.open_streams
        a.close(), b.close()


def test_streaming_clients_reconnect_after_a_hub_restart_on_the_same_port():
    server = HubServer("127.0.0.1:0", timeout_s=1.0).start()
    port, first_id = server.port, server.hub_id
    a = HubClient(f"127.0.0.1:{port}", 1, deadline_s=0.5)
    b = HubClient(f"127.0.0.1:{port}", 2, deadline_s=0.5)
    a.exchange([1.0]), b.exchange([2.0])
    server.stop()
    with pytest.raises(HubUnavailable):
        a.exchange([1.5])
    with pytest.raises(ConnectionError):              # HubUnavailable is a ConnectionError
        b.exchange([2.5])
    server = HubServer(f"127.0.0.1:{port}", timeout_s=1.0).start()
    try:
        def exchange_ok(client, value):
            try:
                client.exchange([value])
                return True
            except HubUnavailable:
                return False
        assert wait_until(lambda: exchange_ok(a, 3.0), 5.0), "a did not reconnect within 5 s"
        assert wait_until(lambda: exchange_ok(b, 4.0), 5.0), "b did not reconnect within 5 s"
        assert a.hub_id == b.hub_id == server.hub_id != first_id
        assert a.n_subscribes == 2 and b.n_subscribes == 2
        others = a.exchange([3.0])
        assert sorted(others) == [2] and others[2].state[0] == 4.0
        assert others[2].sequence > 1                 # the robot's own sequence goes on
        assert server.open_streams == 2
        a.close(), b.close()
    finally:
        server.stop()


STREAMING_ROBOT = textwrap.dedent("""
    import sys, time
    from comms import HubClient
    hub = HubClient(sys.argv[1], robot_id=int(sys.argv[2]))
    hub.exchange([0.0, 0.0, 0.0])
    print("streaming", flush=True)
    k = 0
    while True:                      # exchange at 50 Hz until killed
        k += 1
        hub.exchange([float(k), 0.0, 0.0])
        time.sleep(0.02)
""")


def test_a_killed_streaming_robot_frees_its_stream_and_expires(short_hub):
    hub = short_hub
    proc = subprocess.Popen([sys.executable, "-c", STREAMING_ROBOT, addr(hub), "7"], cwd=ROOT,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "streaming", proc.stderr.read()
        with HubClient(addr(hub), 1) as a:
            assert wait_until(lambda: 7 in a.exchange([1.0, 1.0, 1.0]), 3.0)
            assert hub.open_streams == 2
            proc.send_signal(signal.SIGKILL)
            proc.wait(5)
            # the hub notices the dead connection, ends that stream, and the entry expires
            assert wait_until(lambda: hub.open_streams == 1, 5.0), hub.open_streams
            assert wait_until(lambda: 7 not in a.exchange([1.0, 1.0, 1.0]), 3.0)
            assert hub.robot_ids() == [1]
    finally:
        proc.kill()
        proc.wait(5)
        proc.stdout.close(), proc.stderr.close()
