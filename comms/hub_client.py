"""The robot's side of the hub (``comms/hub.py``): :class:`HubClient` and :class:`RobotState`.

One client per robot: it subscribes once, then publishes its own state and
fetches the others' (``exchange()`` does both in one round trip on a
long-lived stream). Every call has a deadline and raises
:class:`HubUnavailable` when the hub does not answer in time; a hub that
restarted is re-subscribed to transparently. The rules the hub enforces and
a robot's control loop are in the docstring of ``comms/hub.py``, which also
re-exports everything here (``from comms.hub import HubClient`` works).
"""

from __future__ import annotations

import math
import threading
from typing import NamedTuple

import grpc
import numpy as np

from comms import hub_pb2, hub_pb2_grpc
from comms.hub_transport import (ExchangeStream, HubError, checked_state, client_channel,
                                 host_of, hub_error)

__all__ = ["HubClient", "RobotState"]
Code = grpc.StatusCode


class RobotState(NamedTuple):
    """One other robot as fetched: state (state_dim,), sequence, stamp (publisher's
    clock, s since the epoch) and age_s (hub's clock, s since it was received)."""
    state: np.ndarray
    sequence: int
    stamp: float
    age_s: float


def _robot_states(robots) -> dict[int, RobotState]:
    """A reply's repeated RobotState messages as {robot_id: RobotState}."""
    return {r.robot_id: RobotState(np.array(r.state, dtype=np.float64), r.sequence,
                                   r.stamp, r.age_s) for r in robots}


class HubClient:
    """A robot's connection to the hub.

    Parameters
    ----------
    address : "host:port" of the hub.
    robot_id : this robot's id (int, 0 ... 2**32 - 1), unique on the hub.
    deadline_s : deadline of every call (s).
    subscribe : subscribe in the constructor (default), so a taken id or an
        unreachable hub fails here; False defers it to the first call.
    stream : how ``exchange()`` talks to the hub: True (default) one message
        on this robot's long-lived Exchange stream per call (one round trip);
        False a Publish and then a Fetch call. publish() and fetch() are
        single calls either way.

    Attributes after subscribing: ``state_dim`` (0 while the hub has not fixed
    it), ``timeout_s`` (the hub's expiry, s), ``hub_id`` (changes when the hub
    restarts) and ``n_subscribes`` (1 + the number of automatic re-subscribes).
    """

    def __init__(self, address: str, robot_id: int, *, deadline_s: float = 1.0,
                 subscribe: bool = True, max_message_bytes: int = 1 << 22, stream: bool = True):
        host_of(address)
        if isinstance(robot_id, bool) or int(robot_id) != robot_id or not 0 <= robot_id < 2**32:
            raise ValueError(f"robot_id: expected an int in [0, 2**32), got {robot_id!r}")
        if not (math.isfinite(deadline_s) and deadline_s > 0):
            raise ValueError(f"deadline_s: expected a positive number of seconds, got {deadline_s!r}")
        self.address, self.robot_id, self.deadline_s = address, int(robot_id), float(deadline_s)
        self.stream = bool(stream)
        self._channel = client_channel(address, max_message_bytes)
        self._stub = hub_pb2_grpc.HubStub(self._channel)
        self._exchange = ExchangeStream(self._stub, self.deadline_s)   # opened by the first exchange()
        self._lock = threading.Lock()     # guards token, sequence and the hub's parameters
        self._token: bytes | None = None
        self._sequence = 0
        self._closed = False
        self.state_dim, self.timeout_s, self.hub_id, self.n_subscribes = 0, math.nan, None, 0
        if subscribe:
            self.subscribe()

    # ---- calls ------------------------------------------------------------

    def _rpc(self, name: str, request, wait_for_ready: bool = False):
        """One call of RPC ``name`` with the deadline. A refusal raises HubError
        (``.code``: the status); no answer in time raises HubUnavailable."""
        if self._closed:
            raise HubError(f"HubClient of robot_id {self.robot_id} is closed")
        try:
            if name == "Exchange":
                return self._exchange.round_trip(request)
            return getattr(self._stub, name)(request, timeout=self.deadline_s,
                                             wait_for_ready=wait_for_ready)
        except grpc.RpcError as err:
            raise hub_error(err, name, self.address, self.robot_id, self.deadline_s) from None

    def subscribe(self) -> None:
        """Join the hub (again): get a fresh token. Waits up to deadline_s for the hub."""
        reply = self._rpc("Subscribe", hub_pb2.SubscribeRequest(robot_id=self.robot_id),
                          wait_for_ready=True)
        with self._lock:
            self._token, self.hub_id = reply.token, reply.hub_id
            self.state_dim, self.timeout_s = reply.state_dim, reply.timeout_s
            self.n_subscribes += 1

    def _authorised(self, name: str, make_request):
        """Call RPC ``name`` with our token. If the hub no longer knows us (it
        restarted, or our entry expired), subscribe again once and repeat."""
        for attempt in (0, 1):
            with self._lock:
                token = self._token
            if token is None:                  # subscribe=False, or a re-subscribe failed
                self._resubscribe(None)
                with self._lock:
                    token = self._token
            try:
                return self._rpc(name, make_request(token))
            except HubError as err:
                if err.code != Code.NOT_FOUND or attempt == 1:
                    raise
                self._resubscribe(token)

    def _resubscribe(self, stale_token: bytes | None) -> None:
        with self._lock:
            if self._token != stale_token:     # another thread already did it
                return
            self._token = None
        self.subscribe()

    def _send_state(self, rpc: str, state_vector, stamp: float | None):
        """Check a state, give it the next sequence number and send it by ``rpc``
        ("Publish" or "Exchange"); return the hub's reply."""
        values, stamp = checked_state(state_vector, stamp, self.state_dim)
        with self._lock:
            self._sequence += 1
            sequence = self._sequence
        reply = self._authorised(rpc, lambda token: hub_pb2.PublishRequest(
            robot_id=self.robot_id, token=token, sequence=sequence, stamp=stamp, state=values))
        with self._lock:
            self.hub_id, self.state_dim = reply.hub_id, self.state_dim or len(values)
        return reply

    def publish(self, state_vector, stamp: float | None = None) -> bool:
        """Replace this robot's entry on the hub.

        state_vector : (state_dim,) finite floats (units and frame by team agreement,
            e.g. world-frame pose and velocity in SI units).
        stamp : when the state was measured, s since the Unix epoch (default: now).
        Returns False if the hub kept a newer message of this robot instead.
        """
        return self._send_state("Publish", state_vector, stamp).accepted

    def exchange(self, state_vector, stamp: float | None = None) -> dict[int, RobotState]:
        """Publish this robot's state and fetch the others', in one round trip.

        state_vector, stamp : as for publish(), with the same checks.
        Returns what fetch_states() would right after the publish: every other
        live robot, {robot_id: RobotState(state (state_dim,), sequence, stamp, age_s)},
        read by the hub after it stored this state. Deadline, errors and the
        transparent re-subscribe are those of publish() and fetch(); how the
        call travels is the constructor's ``stream`` option.
        """
        if not self.stream:
            self.publish(state_vector, stamp)
            return self.fetch_states()
        return _robot_states(self._send_state("Exchange", state_vector, stamp).robots)

    @property
    def sequence(self) -> int:
        """Sequence number of this robot's last publish (1, 2, ...)."""
        return self._sequence

    def fetch_states(self) -> dict[int, RobotState]:
        """Every other live robot: {robot_id: RobotState(state, sequence, stamp, age_s)}."""
        reply = self._authorised("Fetch", lambda token: hub_pb2.FetchRequest(
            robot_id=self.robot_id, token=token))
        with self._lock:
            self.hub_id = reply.hub_id
        return _robot_states(reply.robots)

    def fetch(self) -> dict[int, tuple[np.ndarray, float]]:
        """Every other live robot: {robot_id: (state (state_dim,), stamp in s)}."""
        return {rid: (s.state, s.stamp) for rid, s in self.fetch_states().items()}

    def close(self) -> None:
        """Leave the hub at once (best effort) and close the connection. Idempotent."""
        self._exchange.close()
        with self._lock:
            token, self._token = self._token, None
        if token is not None:
            try:
                self._rpc("Unsubscribe",
                          hub_pb2.UnsubscribeRequest(robot_id=self.robot_id, token=token))
            except HubError:
                pass        # hub gone or entry already expired: nothing to remove
        self._closed = True
        self._channel.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
