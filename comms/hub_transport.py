"""How the hub's messages travel: the gRPC plumbing under comms/hub.py.

comms/hub.py holds what the hub does (its rules, the client's behaviour);
this module holds how gRPC carries it, so that file reads top to bottom:

* ``host_of`` / ``LOOPBACK_HOSTS``: address parsing shared by server and client;
* ``grpc_server`` and ``client_channel``: the server and channel options
  (and a parser for streamed messages that works around a gRPC hang);
* ``checked_state``: the client's checks of a state before it is sent;
* ``HubError`` / ``HubUnavailable`` and ``hub_error``: what a gRPC failure
  becomes for the robot's code (both are re-exported by comms/hub.py);
* ``ExchangeStream``: a robot's long-lived bidirectional ``Hub.Exchange``
  stream, one message in flight, with a deadline per round trip.

Why a watchdog keeps the stream's deadline: gRPC gives a streaming call one
deadline for its whole life, so each round trip's deadline is kept here by a
thread that cancels the call when a reply is later than ``deadline_s``.
Cancelling is needed beyond ending the wait: a late reply left on the stream
would otherwise be read as the answer to the next message. A stream that
failed or was cancelled is done, and the next message opens a new one. The
watchdog is not woken per message (that would put a thread switch into every
round trip): it sleeps ``deadline_s`` at a time and, when it finds a message
waiting, sleeps until exactly that message's deadline.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from concurrent import futures

import grpc
import numpy as np

LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]", "::1")


def host_of(address: str) -> str:
    """'127.0.0.1:50051' -> '127.0.0.1'; '[::1]:0' -> '[::1]'."""
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(f"address: expected 'host:port', got {address!r}")
    return host


def grpc_server(servicer, add_to_server, address: str, max_message_bytes: int,
                n_threads: int) -> tuple[grpc.Server, int]:
    """A started gRPC server with ``servicer`` bound to ``address``; returns (server, port).

    add_to_server : the generated ``add_HubServicer_to_server``; its handlers
        are registered as generated, except that client-streamed messages are
        parsed by ``lenient_parser`` (see there why).
    Raises OSError if the address cannot be bound (e.g. the port is in use)."""
    server = grpc.server(
        futures.ThreadPoolExecutor(max_workers=n_threads, thread_name_prefix="hub"),
        options=[("grpc.max_receive_message_length", max_message_bytes),
                 ("grpc.max_send_message_length", max_message_bytes),
                 # gRPC enables SO_REUSEPORT by default, which would let a
                 # second hub silently share a port with the first.
                 ("grpc.so_reuseport", 0)])
    table = _HandlerTable()
    add_to_server(servicer, table)
    for name, h in table.handlers.items():
        if h.request_streaming:
            table.handlers[name] = h._replace(request_deserializer=lenient_parser(h.request_deserializer))
    server.add_generic_rpc_handlers((grpc.method_handlers_generic_handler(table.service, table.handlers),))
    server.add_registered_method_handlers(table.service, table.handlers)
    try:
        port = server.add_insecure_port(address)
    except RuntimeError as err:
        raise OSError(f"address: cannot bind {address!r} (port in use?): {err}") from None
    if port == 0:
        raise OSError(f"address: cannot bind {address!r} (port in use?)")
    server.start()
    return server, port


class _HandlerTable:
    """Stands in for the server while the generated code registers its handlers."""

    def add_generic_rpc_handlers(self, handlers):
        pass                                   # the same table arrives below

    def add_registered_method_handlers(self, service: str, handlers: dict):
        self.service, self.handlers = service, dict(handlers)


class Unparsable:
    """Given to a stream handler in place of a message whose bytes do not parse;
    ``details`` says what was wrong. The handler refuses it (INTERNAL)."""

    def __init__(self, details: str):
        self.details = details


def lenient_parser(parse):
    """``parse`` (bytes -> message), returning an Unparsable instead of raising.

    Why: when gRPC's own parser fails on a message of a client stream, it
    sends INTERNAL to the client but never marks that receive as done, so the
    call never finishes on the server and ``server.stop()`` then waits forever
    (grpcio 1.86). A parser that cannot fail lets the handler refuse the
    message with the same INTERNAL status and end the call cleanly."""
    def parse_or_flag(data: bytes):
        try:
            return parse(data)
        except Exception as err:               # protobuf's DecodeError, or anything a parser raises
            return Unparsable(f"Exception deserializing request! ({type(err).__name__}: {err})")
    return parse_or_flag


def client_channel(address: str, max_message_bytes: int) -> grpc.Channel:
    """An insecure channel to the hub that reconnects quickly after a hub restart."""
    return grpc.insecure_channel(address, options=[
        ("grpc.max_receive_message_length", int(max_message_bytes)),
        ("grpc.max_send_message_length", int(max_message_bytes)),
        # gRPC's default reconnect backoff grows to 120 s; a robot wants its hub back at once.
        ("grpc.initial_reconnect_backoff_ms", 100),
        ("grpc.min_reconnect_backoff_ms", 100),
        ("grpc.max_reconnect_backoff_ms", 500)])


class HubError(RuntimeError):
    """The hub refused a call; ``.code`` is the grpc.StatusCode, ``.details`` its message."""

    def __init__(self, message: str, code: grpc.StatusCode | None = None, details: str = ""):
        super().__init__(message)
        self.code, self.details = code, details


class HubUnavailable(HubError, ConnectionError):
    """The hub did not answer within the deadline, or stopped while answering
    (down, restarting, wrong address). Retrying later is the remedy."""


# Statuses that mean "no answer" rather than "refused". CANCELLED comes when
# the hub shut down while the call was in flight, and when the watchdog below
# ended a stream whose reply was late.
_NO_ANSWER = (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED,
              grpc.StatusCode.CANCELLED)


def hub_error(err: grpc.RpcError, rpc: str, address: str, robot_id: int,
              deadline_s: float) -> HubError:
    """The exception for a failed call of ``rpc``: HubUnavailable or HubError."""
    code, details = err.code(), err.details() or ""
    if code in _NO_ANSWER:
        return HubUnavailable(f"hub at {address} did not answer {rpc} within {deadline_s:g} s "
                              f"({code.name}: {details})", code, details)
    return HubError(f"hub refused {rpc} of robot_id {robot_id}: {code.name}: {details}",
                    code, details)


def checked_state(state_vector, stamp: float | None, state_dim: int) -> tuple[list, float]:
    """Check a state before it is sent; return (values as a list of floats, stamp in s).

    state_vector : (state_dim,) finite floats; ``state_dim`` 0 accepts any length >= 1.
    stamp : s since the Unix epoch, or None for now."""
    x = np.asarray(state_vector, dtype=np.float64)
    if x.ndim != 1 or x.size == 0:
        raise ValueError(f"state_vector: expected a non-empty 1-D array, got shape {x.shape}")
    if state_dim and x.size != state_dim:
        raise ValueError(f"state_vector: expected length {state_dim} (the hub's state_dim), "
                         f"got {x.size}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"state_vector: every value must be finite, got {x}")
    stamp = time.time() if stamp is None else float(stamp)
    if not math.isfinite(stamp):
        raise ValueError(f"stamp: expected a finite time in seconds, got {stamp}")
    return x.tolist(), stamp


class ExchangeStream:
    """A robot's Exchange stream to the hub: opened on first use, again after a failure.

    stub : a ``hub_pb2_grpc.HubStub``.
    deadline_s : longest wait for one reply (s); a later reply cancels the call.

    Thread-safe: messages from several threads go one at a time, which is also
    what keeps every reply matched to its message.
    """

    def __init__(self, stub, deadline_s: float):
        self._stub, self.deadline_s = stub, float(deadline_s)
        self._lock = threading.Lock()
        self._call: _OpenCall | None = None

    def round_trip(self, request):
        """Send one ``PublishRequest``; return its ``ExchangeReply``.

        Raises ``grpc.RpcError``: the hub's status for a refused message,
        CANCELLED after the deadline (or when the hub shut down), UNAVAILABLE
        when the hub cannot be reached; HubUnavailable if the stream ended
        without a status (the hub never ends one so on purpose). After any of
        these the stream is closed and the next call opens a new one."""
        with self._lock:
            if self._call is None:
                self._call = _OpenCall(self._stub, self.deadline_s)
            try:
                reply = self._call.round_trip(request)
            except grpc.RpcError:
                self._close_call()
                raise
            if reply is None:
                self._close_call()
                raise HubUnavailable("the hub ended the Exchange stream without a status",
                                     grpc.StatusCode.UNAVAILABLE)
            return reply

    def _close_call(self) -> None:
        if self._call is not None:
            self._call.close()
            self._call = None

    def close(self) -> None:
        """End the open stream, if any (a clean half-close). Idempotent."""
        with self._lock:
            self._close_call()


class _OpenCall:
    """One open ``Hub.Exchange`` call and the watchdog that keeps its deadlines.

    Not thread-safe (ExchangeStream serialises the round trips)."""

    def __init__(self, stub, deadline_s: float):
        self.deadline_s = deadline_s
        self._requests: queue.SimpleQueue = queue.SimpleQueue()
        # gRPC's own sending thread pulls the requests from this iterator and
        # half-closes the stream when it ends (at the sentinel None).
        self._call = stub.Exchange(iter(self._requests.get, None))
        self._lock = threading.Lock()          # guards _sent_at against the watchdog
        self._sent_at: float | None = None     # monotonic time of the message awaiting its reply
        self._done = threading.Event()
        threading.Thread(target=self._watch, name="hub-exchange-deadline", daemon=True).start()

    def round_trip(self, request):
        with self._lock:
            self._sent_at = time.monotonic()
        self._requests.put(request)
        try:
            return next(self._call)
        except StopIteration:
            return None
        finally:
            with self._lock:
                self._sent_at = None

    def _watch(self) -> None:
        wait = self.deadline_s
        while not self._done.wait(wait):
            with self._lock:
                sent_at = self._sent_at
                wait = (self.deadline_s if sent_at is None
                        else sent_at + self.deadline_s - time.monotonic())
                if wait > 0:
                    continue
            self._call.cancel()                # next() in round_trip raises CANCELLED
            return

    def close(self) -> None:
        # Always put the end marker, after a failure too: gRPC's sending thread
        # waits on the request queue until it sees it.
        self._done.set()
        self._requests.put(None)
