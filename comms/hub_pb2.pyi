from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class SubscribeRequest(_message.Message):
    __slots__ = ("robot_id",)
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    robot_id: int
    def __init__(self, robot_id: _Optional[int] = ...) -> None: ...

class SubscribeReply(_message.Message):
    __slots__ = ("token", "state_dim", "timeout_s", "hub_id")
    TOKEN_FIELD_NUMBER: _ClassVar[int]
    STATE_DIM_FIELD_NUMBER: _ClassVar[int]
    TIMEOUT_S_FIELD_NUMBER: _ClassVar[int]
    HUB_ID_FIELD_NUMBER: _ClassVar[int]
    token: bytes
    state_dim: int
    timeout_s: float
    hub_id: int
    def __init__(self, token: _Optional[bytes] = ..., state_dim: _Optional[int] = ..., timeout_s: _Optional[float] = ..., hub_id: _Optional[int] = ...) -> None: ...

class PublishRequest(_message.Message):
    __slots__ = ("robot_id", "token", "sequence", "stamp", "state")
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    TOKEN_FIELD_NUMBER: _ClassVar[int]
    SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    STAMP_FIELD_NUMBER: _ClassVar[int]
    STATE_FIELD_NUMBER: _ClassVar[int]
    robot_id: int
    token: bytes
    sequence: int
    stamp: float
    state: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, robot_id: _Optional[int] = ..., token: _Optional[bytes] = ..., sequence: _Optional[int] = ..., stamp: _Optional[float] = ..., state: _Optional[_Iterable[float]] = ...) -> None: ...

class PublishReply(_message.Message):
    __slots__ = ("accepted", "hub_id")
    ACCEPTED_FIELD_NUMBER: _ClassVar[int]
    HUB_ID_FIELD_NUMBER: _ClassVar[int]
    accepted: bool
    hub_id: int
    def __init__(self, accepted: _Optional[bool] = ..., hub_id: _Optional[int] = ...) -> None: ...

class FetchRequest(_message.Message):
    __slots__ = ("robot_id", "token")
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    TOKEN_FIELD_NUMBER: _ClassVar[int]
    robot_id: int
    token: bytes
    def __init__(self, robot_id: _Optional[int] = ..., token: _Optional[bytes] = ...) -> None: ...

class RobotState(_message.Message):
    __slots__ = ("robot_id", "sequence", "stamp", "age_s", "state")
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    STAMP_FIELD_NUMBER: _ClassVar[int]
    AGE_S_FIELD_NUMBER: _ClassVar[int]
    STATE_FIELD_NUMBER: _ClassVar[int]
    robot_id: int
    sequence: int
    stamp: float
    age_s: float
    state: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, robot_id: _Optional[int] = ..., sequence: _Optional[int] = ..., stamp: _Optional[float] = ..., age_s: _Optional[float] = ..., state: _Optional[_Iterable[float]] = ...) -> None: ...

class FetchReply(_message.Message):
    __slots__ = ("robots", "hub_id")
    ROBOTS_FIELD_NUMBER: _ClassVar[int]
    HUB_ID_FIELD_NUMBER: _ClassVar[int]
    robots: _containers.RepeatedCompositeFieldContainer[RobotState]
    hub_id: int
    def __init__(self, robots: _Optional[_Iterable[_Union[RobotState, _Mapping]]] = ..., hub_id: _Optional[int] = ...) -> None: ...

class ExchangeReply(_message.Message):
    __slots__ = ("accepted", "robots", "hub_id")
    ACCEPTED_FIELD_NUMBER: _ClassVar[int]
    ROBOTS_FIELD_NUMBER: _ClassVar[int]
    HUB_ID_FIELD_NUMBER: _ClassVar[int]
    accepted: bool
    robots: _containers.RepeatedCompositeFieldContainer[RobotState]
    hub_id: int
    def __init__(self, accepted: _Optional[bool] = ..., robots: _Optional[_Iterable[_Union[RobotState, _Mapping]]] = ..., hub_id: _Optional[int] = ...) -> None: ...

class UnsubscribeRequest(_message.Message):
    __slots__ = ("robot_id", "token")
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    TOKEN_FIELD_NUMBER: _ClassVar[int]
    robot_id: int
    token: bytes
    def __init__(self, robot_id: _Optional[int] = ..., token: _Optional[bytes] = ...) -> None: ...

class UnsubscribeReply(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...
