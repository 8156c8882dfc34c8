"""``multientity hub``: run the robots' gRPC hub (comms/hub.py) until Ctrl-C.

    multientity hub                          # 127.0.0.1:50051, until Ctrl-C / SIGTERM
    multientity hub --port 0 --duration 10   # a free port, stop after 10 s

Prints the address robots connect to (``HubClient(address, robot_id)``) on
its first line, then one status line every ``--status-every`` seconds.
"""

from __future__ import annotations

import signal
import sys
import threading
import time


HELP = "run the gRPC hub robots use to share their states (loopback by default)"


def add_arguments(parser) -> None:
    parser.add_argument("--host", default="127.0.0.1",
                        help="interface to bind (default loopback; anything else needs --allow-remote)")
    parser.add_argument("--port", type=int, default=50051, help="port (0 picks a free one)")
    parser.add_argument("--allow-remote", action="store_true",
                        help="allow a non-loopback --host (no TLS: use on a trusted network only)")
    parser.add_argument("--state-dim", type=int, default=None,
                        help="length of every robot's state vector (default: fixed by the first publish)")
    parser.add_argument("--timeout", type=float, default=1.0,
                        help="seconds without a publish after which a robot drops out")
    parser.add_argument("--max-message-bytes", type=int, default=1 << 20,
                        help="largest message accepted (bytes)")
    parser.add_argument("--max-robots", type=int, default=256, help="most robots at once")
    parser.add_argument("--duration", type=float, default=None,
                        help="stop after this many seconds (default: run until Ctrl-C)")
    parser.add_argument("--status-every", type=float, default=5.0,
                        help="seconds between status lines (0: none)")


def run(args) -> int:
    from comms import HubServer        # gRPC only for the commands that use it

    if args.duration is not None and not args.duration > 0:
        raise SystemExit(f"--duration: expected a positive number of seconds, got {args.duration}")
    host = f"[{args.host}]" if ":" in args.host and not args.host.startswith("[") else args.host
    try:
        server = HubServer(f"{host}:{args.port}", state_dim=args.state_dim, timeout_s=args.timeout,
                           max_message_bytes=args.max_message_bytes, max_robots=args.max_robots,
                           allow_remote=args.allow_remote).start()
    except (ValueError, OSError) as err:
        print(f"multientity hub: error: {err}", file=sys.stderr)
        return 2
    # Ctrl-C (SIGINT) and SIGTERM both end the loop below, then stop the server.
    # SIGINT is installed explicitly: a process started in the background
    # inherits it ignored, and would then never see a KeyboardInterrupt.
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    print(f"hub listening on {host}:{server.port} (state_dim {args.state_dim or 'set by first publish'}, "
          f"time-out {args.timeout:g} s); Ctrl-C stops it", flush=True)
    t0 = time.monotonic()
    next_status = t0 + args.status_every if args.status_every > 0 else float("inf")
    try:
        while not stop.is_set():
            now = time.monotonic()
            if args.duration is not None and now - t0 >= args.duration:
                break
            if now >= next_status:
                c = server.counts
                left = "" if args.duration is None else f", {args.duration - (now - t0):.0f} s left"
                print(f"[{now - t0:6.1f} s] robots {server.robot_ids()}  publishes {c['publish']}  "
                      f"fetches {c['fetch']}  rejected {c['rejected']}  expired {c['expired']}{left}",
                      flush=True)
                next_status += args.status_every
            stop.wait(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        server.stop()
    c = server.counts
    print(f"hub stopped after {time.monotonic() - t0:.1f} s: {c['subscribe']} subscribes, "
          f"{c['publish']} publishes, {c['fetch']} fetches, {c['rejected']} rejected", flush=True)
    return 0
