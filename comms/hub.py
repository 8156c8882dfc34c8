"""The robots' hub: a gRPC server that keeps every robot's latest state.

This is the paper's communication pipeline (appendix "gRPC communication
framework"): a server holds a buffer of robot id -> latest message; every
robot runs a client that *subscribes* once, then keeps *publishing* its own
state and *fetching* the others' states, which its policy feeds to the
neighbour encoder (the GEE). This file is the server; the robot's client,
:class:`HubClient`, is ``comms/hub_client.py`` (imported from here as well).
The wire format is ``comms/hub.proto``; the gRPC plumbing (server options,
the client's stream) is ``comms/hub_transport.py``.

    server = HubServer("127.0.0.1:0", state_dim=7, timeout_s=1.0)
    server.start()                        # server.port is the bound port
    with HubClient(f"127.0.0.1:{server.port}", robot_id=1) as hub:   # subscribes
        hub.publish(state)                # state (state_dim,) float, any units you agree on
        others = hub.fetch()              # {robot_id: (state (state_dim,), stamp_s)}
        others = hub.exchange(state)      # both at once: {robot_id: RobotState}
    server.stop()

``exchange`` is the fast path: one message on a long-lived bidirectional
stream per robot (``Hub.Exchange``), answered with the others' latest states,
instead of two calls. Each message obeys every rule of a Publish below.

Rules the server enforces (each broken rule is a gRPC status with a message,
and never touches another robot's entry):

* Subscribe hands out a random per-robot **token**; only its holder may
  publish to (or remove) that id. An id that is live cannot be taken over
  (ALREADY_EXISTS) until it leaves or expires.
* Every state vector has the hub's fixed length ``state_dim`` (given to the
  server, or fixed by the first accepted publish) and only finite values.
* Each entry keeps the newest message by the publisher's **sequence number**;
  an older or repeated one is ignored (reply ``accepted = False``).
* An entry not refreshed by a publish for ``timeout_s`` (hub's monotonic
  clock) **expires**: a robot that vanished drops out of the others' fetch,
  which the GEE handles by construction (fewer rows in the neighbour mask).
* Messages above ``max_message_bytes`` are refused by gRPC itself
  (RESOURCE_EXHAUSTED); bytes that do not parse as the request message are
  refused (INTERNAL).
* On an Exchange stream, a refused message ends that stream with its status;
  the client opens a new stream for its next message. At most ``max_robots``
  streams are open at once (RESOURCE_EXHAUSTED beyond).

Security: the server binds to loopback unless ``allow_remote=True``; there is
no TLS, so a token only stops robots from writing each other's entries by
mistake, not an attacker on the network.

In a robot process (what a deployment loop does at every policy step)::

    hub = HubClient(address, robot_id=me, deadline_s=0.05)
    while running:
        try:
            neighbours = hub.exchange(my_state)     # world frame, as the team agreed
        except HubUnavailable:
            neighbours = {}                         # hub down: act alone (GEE mask all False)
        action = policy.act(observation(my_state, neighbours))

Client behaviour: every call has a deadline (``deadline_s``). A call that
cannot reach the hub raises :class:`HubUnavailable` at once instead of
stalling the robot's control loop; once the hub answers again (same address,
e.g. after a restart) the client notices that its id is unknown (NOT_FOUND),
subscribes again and repeats the call, transparently; a failed stream is
replaced by a new one on the next exchange. A client may be shared by several
threads of one robot process (e.g. a publisher loop and the policy's fetch).
"""

from __future__ import annotations

import hmac
import math
import secrets
import threading
import time

import grpc

from comms import hub_pb2, hub_pb2_grpc
from comms.hub_client import HubClient, RobotState
from comms.hub_transport import (LOOPBACK_HOSTS, HubError, HubUnavailable, Unparsable,
                                 grpc_server, host_of)

__all__ = ["HubServer", "HubClient", "HubError", "HubUnavailable", "RobotState"]
Code = grpc.StatusCode


class HubServer(hub_pb2_grpc.HubServicer):
    """The hub: latest (state, sequence, stamp) of every subscribed robot id.

    Parameters
    ----------
    address : "host:port" to bind; port 0 picks a free one (read ``.port``).
    state_dim : length of every state vector; None lets the first accepted
        publish fix it for the lifetime of this server.
    timeout_s : an entry not refreshed by a publish for this long (s) expires.
    max_message_bytes : largest request/reply gRPC accepts (bytes).
    max_robots : most ids subscribed at once (bounds the hub's memory).
    max_workers : handler threads for the unary calls; every open Exchange
        stream (at most max_robots) runs on a thread of its own besides.
    allow_remote : must be True to bind anything but loopback.

    All state lives in ``self._entries`` and ``self._state_dim``, guarded by
    ``self._lock``; gRPC calls the handlers from many threads at once.
    """

    class _Entry:
        """One robot's slot. ``received`` is the hub's monotonic clock (s) of
        the subscribe or the last accepted publish; ``state`` is None until
        the first publish."""
        __slots__ = ("token", "received", "sequence", "stamp", "state")

        def __init__(self, token: bytes, now: float):
            self.token, self.received = token, now
            self.sequence, self.stamp, self.state = 0, 0.0, None

    def __init__(self, address: str = "127.0.0.1:0", *, state_dim: int | None = None,
                 timeout_s: float = 1.0, max_message_bytes: int = 1 << 20,
                 max_robots: int = 256, max_workers: int = 8, allow_remote: bool = False):
        host = host_of(address)
        if host not in LOOPBACK_HOSTS and not allow_remote:
            raise ValueError(f"address: {address!r} is not loopback; pass allow_remote=True "
                             "to expose the hub (no TLS) on the network")
        if state_dim is not None and (int(state_dim) != state_dim or state_dim < 1):
            raise ValueError(f"state_dim: expected a positive int or None, got {state_dim!r}")
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"timeout_s: expected a positive number of seconds, got {timeout_s!r}")
        for name, value in (("max_message_bytes", max_message_bytes),
                            ("max_robots", max_robots), ("max_workers", max_workers)):
            if int(value) != value or value < 1:
                raise ValueError(f"{name}: expected a positive int, got {value!r}")
        self.address, self.timeout_s = address, float(timeout_s)
        self.max_message_bytes, self.max_robots = int(max_message_bytes), int(max_robots)
        self._max_workers = int(max_workers)
        self._state_dim = None if state_dim is None else int(state_dim)
        self._lock = threading.Lock()
        self._entries: dict[int, HubServer._Entry] = {}
        self._server: grpc.Server | None = None
        self._started = False
        self.port: int | None = None
        self.hub_id = secrets.randbits(64)   # random per server: clients can see a restart
        self._open_streams = 0
        self.counts = {"subscribe": 0, "publish": 0, "fetch": 0, "exchange": 0,
                       "unsubscribe": 0, "rejected": 0, "expired": 0}

    # ---- life cycle ---------------------------------------------------------

    def start(self) -> "HubServer":
        """Bind and serve (returns at once; handlers run on their own threads).

        A HubServer starts once; to restart a hub, make a new HubServer (it
        knows no robot, and the clients re-subscribe by themselves)."""
        if self._started:
            raise RuntimeError("HubServer.start: a HubServer starts once; make a new one to restart")
        self._started = True
        # An open Exchange stream holds a handler thread for its lifetime: size
        # the pool so that max_workers stay free for unary calls even with
        # max_robots streams open (the pool starts its threads on demand).
        self._server, self.port = grpc_server(self, hub_pb2_grpc.add_HubServicer_to_server,
                                              self.address, self.max_message_bytes,
                                              self._max_workers + self.max_robots)
        return self

    def stop(self, grace_s: float = 0.2) -> None:
        """Stop serving; calls in flight get ``grace_s`` seconds to finish. Idempotent."""
        if self._server is not None:
            self._server.stop(grace_s).wait()
            self._server = None

    def __enter__(self):
        return self if self._started else self.start()

    def __exit__(self, *exc):
        self.stop()

    @property
    def state_dim(self) -> int | None:
        return self._state_dim

    @property
    def open_streams(self) -> int:
        """Exchange streams open now (one per streaming robot)."""
        return self._open_streams

    def robot_ids(self) -> list[int]:
        """Ids currently subscribed and not expired, sorted."""
        with self._lock:
            self._expire(time.monotonic())
            return sorted(self._entries)

    # ---- helpers (call with self._lock held) -------------------------------

    def _expire(self, now: float) -> None:
        """Drop every entry not refreshed within timeout_s."""
        old = [rid for rid, e in self._entries.items() if now - e.received > self.timeout_s]
        for rid in old:
            del self._entries[rid]
        self.counts["expired"] += len(old)

    def _reject(self, context, code: grpc.StatusCode, message: str):
        self.counts["rejected"] += 1
        context.abort(code, message)          # raises: the handler ends here

    def _authorise(self, request, context) -> "_Entry":
        """The caller's entry, after checking that the id is live and the token is its own."""
        entry = self._entries.get(request.robot_id)
        if entry is None:
            self._reject(context, Code.NOT_FOUND,
                         f"robot_id {request.robot_id} is not subscribed (never, or its entry "
                         f"expired after {self.timeout_s:g} s without a publish): subscribe first")
        if not hmac.compare_digest(entry.token, request.token):
            self._reject(context, Code.PERMISSION_DENIED,
                         f"token does not belong to robot_id {request.robot_id}: a robot may "
                         "only write its own entry")
        return entry

    # ---- the RPCs (see hub.proto) --------------------------------------------

    def Subscribe(self, request, context):
        with self._lock:
            now = time.monotonic()
            self._expire(now)
            if request.robot_id in self._entries:
                self._reject(context, Code.ALREADY_EXISTS,
                             f"robot_id {request.robot_id} is live on this hub; it becomes free "
                             f"when that robot unsubscribes or after {self.timeout_s:g} s of silence")
            if len(self._entries) >= self.max_robots:
                self._reject(context, Code.RESOURCE_EXHAUSTED,
                             f"hub is full: max_robots = {self.max_robots}")
            token = secrets.token_bytes(16)
            self._entries[request.robot_id] = self._Entry(token, now)
            self.counts["subscribe"] += 1
            return hub_pb2.SubscribeReply(token=token, state_dim=self._state_dim or 0,
                                          timeout_s=self.timeout_s, hub_id=self.hub_id)

    def _store(self, request, context, now: float) -> bool:
        """Apply one publish (a Publish call or an Exchange message) to the caller's entry.

        Every check comes before the first write, so a refused request changes
        nothing. Returns ``accepted`` (False: not newer than the stored sequence)."""
        entry = self._authorise(request, context)
        state = request.state                          # repeated double
        expected = self._state_dim or len(state)
        if len(state) != expected or expected == 0:
            self._reject(context, Code.INVALID_ARGUMENT,
                         f"state has {len(state)} values; this hub's state_dim is "
                         f"{self._state_dim if self._state_dim else 'not fixed yet (needs >= 1)'}")
        bad = next((i for i, v in enumerate(state) if not math.isfinite(v)), None)
        if bad is not None:
            self._reject(context, Code.INVALID_ARGUMENT,
                         f"state[{bad}] is {state[bad]}: every value must be finite")
        if not math.isfinite(request.stamp):
            self._reject(context, Code.INVALID_ARGUMENT,
                         f"stamp is {request.stamp}: it must be a finite time in seconds")
        self.counts["publish"] += 1
        if request.sequence <= entry.sequence:         # late or repeated: keep the newer one
            return False
        self._state_dim = expected
        entry.sequence, entry.stamp, entry.state = request.sequence, request.stamp, list(state)
        entry.received = now
        return True

    def _add_others(self, robots, caller: int, now: float) -> None:
        """Append every live entry but the caller's, by id, to the reply's ``robots``."""
        self.counts["fetch"] += 1
        for rid in sorted(self._entries):
            e = self._entries[rid]
            if rid != caller and e.state is not None:
                robots.add(robot_id=rid, sequence=e.sequence, stamp=e.stamp,
                           age_s=now - e.received, state=e.state)

    def Publish(self, request, context):
        with self._lock:
            now = time.monotonic()
            self._expire(now)
            accepted = self._store(request, context, now)
            return hub_pb2.PublishReply(accepted=accepted, hub_id=self.hub_id)

    def Fetch(self, request, context):
        with self._lock:
            now = time.monotonic()
            self._expire(now)
            self._authorise(request, context)
            reply = hub_pb2.FetchReply(hub_id=self.hub_id)
            self._add_others(reply.robots, request.robot_id, now)
            return reply

    def Exchange(self, request_iterator, context):
        """Stream handler: a Publish then a Fetch for every message, under one
        lock hold (so the reply already reflects every publish acknowledged
        before it). Counted as one publish and one fetch each. A refused
        message ends this stream only; gRPC runs each open stream on a handler
        thread of its own, hence the limit of max_robots open streams."""
        with self._lock:
            if self._open_streams >= self.max_robots:
                self._reject(context, Code.RESOURCE_EXHAUSTED,
                             f"hub has {self._open_streams} Exchange streams open, its limit "
                             f"(max_robots = {self.max_robots}): one stream per robot")
            self._open_streams += 1
        try:
            for request in request_iterator:
                with self._lock:
                    if isinstance(request, Unparsable):    # bytes that are no PublishRequest
                        self._reject(context, Code.INTERNAL, request.details)
                    now = time.monotonic()
                    self._expire(now)
                    reply = hub_pb2.ExchangeReply(accepted=self._store(request, context, now),
                                                  hub_id=self.hub_id)
                    self._add_others(reply.robots, request.robot_id, now)
                    self.counts["exchange"] += 1
                yield reply
        finally:
            with self._lock:
                self._open_streams -= 1

    def Unsubscribe(self, request, context):
        with self._lock:
            self._expire(time.monotonic())
            self._authorise(request, context)
            del self._entries[request.robot_id]
            self.counts["unsubscribe"] += 1
            return hub_pb2.UnsubscribeReply()
