"""Load on loopback: many robots publishing and fetching at a fixed rate, with a hub restart.

Each scenario runs for both paths: "unary" (publish() then fetch_states(),
two calls) and "stream" (exchange(), one message on each robot's stream).
Default suite: 20 clients x 20 Hz for 3 s (restart at 1.5 s).
Slow suite (``python -m pytest -m slow tests/test_comms_load.py``): 20 x 20 Hz for 10 s.

What must hold (no timing figures are asserted; benchmarks/bench_comms.py measures latency):
* no update lost: a fetch (or exchange) that starts after robot j's publish
  of sequence s was acknowledged by the same hub incarnation shows j with
  sequence >= s;
* every fetched sequence is one that robot really published;
* per fetching robot, each other robot's sequence never goes backwards,
  across the restart too (the client keeps counting);
* after the restart every client re-subscribes and sees all the others again.
"""

import bisect
import threading
import time

import pytest

from comms import HubClient, HubServer, HubUnavailable

N_CLIENTS, RATE_HZ, STATE_DIM = 20, 20.0, 6


class Robot(threading.Thread):
    """Publish then fetch (or exchange) every 1/RATE_HZ s; log acks and fetches with their times."""

    def __init__(self, address, robot_id, stream):
        super().__init__(daemon=True)
        self.client = HubClient(address, robot_id, deadline_s=1.0, stream=stream)
        self.t_end, self.stream = None, stream       # set when the run starts
        self.acks = []          # (t_ack, hub_id, sequence) of accepted publishes
        self.fetches = []       # (t_start, hub_id, {robot_id: sequence})
        self.unavailable = 0    # calls that failed while the hub was down
        self.errors = []

    def run(self):
        c, period, k = self.client, 1.0 / RATE_HZ, 0
        next_t = time.monotonic()
        try:
            while time.monotonic() < self.t_end:
                try:
                    k += 1
                    state = [float(c.robot_id), float(k)] + [0.5] * (STATE_DIM - 2)
                    if self.stream:
                        t0 = time.monotonic()             # the hub reads the others after this
                        others = c.exchange(state)
                        self.acks.append((time.monotonic(), c.hub_id, c.sequence))
                    else:
                        if c.publish(state):
                            self.acks.append((time.monotonic(), c.hub_id, c.sequence))
                        t0 = time.monotonic()
                        others = c.fetch_states()
                    self.fetches.append((t0, c.hub_id, {rid: s.sequence for rid, s in others.items()}))
                    for rid, s in others.items():
                        assert s.state[0] == rid, "entry holds another robot's state"
                except HubUnavailable:
                    self.unavailable += 1
                next_t += period
                time.sleep(max(0.0, next_t - time.monotonic()))
        except Exception as err:  # pragma: no cover - reported by the test
            self.errors.append(err)


def run_load(duration_s, restart_at_s, stream):
    server = HubServer("127.0.0.1:0", state_dim=STATE_DIM, timeout_s=2.0, max_workers=8).start()
    address, first_hub = f"127.0.0.1:{server.port}", server.hub_id
    robots = [Robot(address, i, stream) for i in range(1, N_CLIENTS + 1)]
    # The clock starts once every client has subscribed: on a busy machine the
    # 20 subscribes alone can take seconds, which would eat the run.
    t_start = time.monotonic()
    for r in robots:
        r.t_end = t_start + duration_s
        r.start()
    time.sleep(max(0.0, t_start + restart_at_s - time.monotonic()))
    server.stop(grace_s=0.0)
    time.sleep(0.2)
    server = HubServer(address, state_dim=STATE_DIM, timeout_s=2.0, max_workers=8).start()
    try:
        for r in robots:
            r.join(duration_s + 30)
    finally:
        server.stop()
        for r in robots:
            r.client.close()
    return robots, first_hub, server.hub_id


def check(robots, first_hub, second_hub, duration_s):
    ids = {r.client.robot_id for r in robots}
    published = {r.client.robot_id: r.client.sequence for r in robots}
    for r in robots:
        assert not r.errors, r.errors
        assert not r.is_alive(), "robot thread did not finish"
        # the load was real (a quarter of the nominal publishes at least; a starved CI
        # machine reaches ~40 %): the checks below are about correctness, not speed,
        # which bench_comms.py measures
        assert len(r.acks) >= 0.25 * RATE_HZ * duration_s, (r.client.robot_id, len(r.acks))
        assert r.client.n_subscribes == 2, "each client re-subscribes once after the restart"
    # per robot and hub incarnation: ack times (sorted) and the running max sequence
    acks = {}
    for r in robots:
        for t, hub, seq in r.acks:
            times, best = acks.setdefault((r.client.robot_id, hub), ([], []))
            times.append(t)
            best.append(max(seq, best[-1] if best else 0))
    n_checked = 0
    for r in robots:
        me, last_seen = r.client.robot_id, {}
        for t0, hub, seqs in r.fetches:
            assert me not in seqs
            for j in ids - {me}:
                times, best = acks.get((j, hub), ([], []))
                n = bisect.bisect_left(times, t0)           # j's acks before this fetch started
                if n:                                       # j's newest acknowledged update ...
                    assert j in seqs and seqs[j] >= best[n - 1], (me, j, seqs.get(j), best[n - 1])
                    n_checked += 1
                if j in seqs:
                    assert 1 <= seqs[j] <= published[j]      # ... is one j really sent
                    assert seqs[j] >= last_seen.get(j, 0), "sequence went backwards"
                    last_seen[j] = seqs[j]
        hubs = [hub for _, hub, _ in r.fetches]
        assert hubs[0] == first_hub and hubs[-1] == second_hub
        assert set(r.fetches[-1][2]) == ids - {me}, "not every robot back after the restart"
    assert n_checked > len(robots) * (len(robots) - 1) * RATE_HZ * duration_s * 0.25


@pytest.mark.parametrize("path", ["unary", "stream"])
def test_load_20_clients_20_hz_3_s_with_restart(path):
    robots, first, second = run_load(duration_s=3.0, restart_at_s=1.5, stream=path == "stream")
    check(robots, first, second, 3.0)


@pytest.mark.slow
@pytest.mark.parametrize("path", ["unary", "stream"])
def test_load_20_clients_20_hz_10_s_with_restart(path):
    robots, first, second = run_load(duration_s=10.0, restart_at_s=5.0, stream=path == "stream")
    check(robots, first, second, 10.0)
