"""comms: the gRPC hub through which separately running robots share their states.

The core is ``comms/hub.py`` (the server, read top to bottom), beside it the
robot's client ``comms/hub_client.py`` (``exchange()`` is the streaming fast
path; ``comms.hub`` re-exports it) and the gRPC plumbing
``comms/hub_transport.py``; the wire contract is ``comms/hub.proto`` with its
generated code ``hub_pb2*.py`` committed (regenerate with ``python -m
comms.regenerate``). Nothing here imports the rest of the project: what the
numbers of a state mean is agreed between the robots (deployment:
``multientity/deploy.py``).
"""

from comms.hub import HubClient, HubError, HubServer, HubUnavailable, RobotState

__all__ = ["HubServer", "HubClient", "HubError", "HubUnavailable", "RobotState"]
