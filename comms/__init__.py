"""comms: the gRPC hub through which separately running robots share their states.

The core is one file, ``comms/hub.py`` (server and client; ``exchange()`` is
the streaming fast path), with its gRPC plumbing in ``comms/hub_transport.py``;
the wire contract is ``comms/hub.proto`` with its generated code
``hub_pb2*.py`` committed (regenerate with ``python -m comms.regenerate``).
"""

from comms.hub import HubClient, HubError, HubServer, HubUnavailable, RobotState

__all__ = ["HubServer", "HubClient", "HubError", "HubUnavailable", "RobotState"]
