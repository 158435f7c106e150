from collections.abc import Iterable as _Iterable
from collections.abc import Mapping as _Mapping
from typing import ClassVar as _ClassVar

from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper

DESCRIPTOR: _descriptor.FileDescriptor

class Step(_message.Message):
    __slots__ = ("index", "sim_time_ns", "joint_pos", "joint_vel", "gripper", "action", "action_chunk", "action_chunk_rows", "reward", "reward_terms", "events")
    class RewardTermsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: str | None = ..., value: float | None = ...) -> None: ...
    INDEX_FIELD_NUMBER: _ClassVar[int]
    SIM_TIME_NS_FIELD_NUMBER: _ClassVar[int]
    JOINT_POS_FIELD_NUMBER: _ClassVar[int]
    JOINT_VEL_FIELD_NUMBER: _ClassVar[int]
    GRIPPER_FIELD_NUMBER: _ClassVar[int]
    ACTION_FIELD_NUMBER: _ClassVar[int]
    ACTION_CHUNK_FIELD_NUMBER: _ClassVar[int]
    ACTION_CHUNK_ROWS_FIELD_NUMBER: _ClassVar[int]
    REWARD_FIELD_NUMBER: _ClassVar[int]
    REWARD_TERMS_FIELD_NUMBER: _ClassVar[int]
    EVENTS_FIELD_NUMBER: _ClassVar[int]
    index: int
    sim_time_ns: int
    joint_pos: _containers.RepeatedScalarFieldContainer[float]
    joint_vel: _containers.RepeatedScalarFieldContainer[float]
    gripper: float
    action: _containers.RepeatedScalarFieldContainer[float]
    action_chunk: _containers.RepeatedScalarFieldContainer[float]
    action_chunk_rows: int
    reward: float
    reward_terms: _containers.ScalarMap[str, float]
    events: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, index: int | None = ..., sim_time_ns: int | None = ..., joint_pos: _Iterable[float] | None = ..., joint_vel: _Iterable[float] | None = ..., gripper: float | None = ..., action: _Iterable[float] | None = ..., action_chunk: _Iterable[float] | None = ..., action_chunk_rows: int | None = ..., reward: float | None = ..., reward_terms: _Mapping[str, float] | None = ..., events: _Iterable[str] | None = ...) -> None: ...

class Tensor(_message.Message):
    __slots__ = ("shape", "dtype", "data")
    class DType(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
        __slots__ = ()
        DTYPE_UNSPECIFIED: _ClassVar[Tensor.DType]
        FLOAT32: _ClassVar[Tensor.DType]
        FLOAT64: _ClassVar[Tensor.DType]
        UINT8: _ClassVar[Tensor.DType]
        UINT16: _ClassVar[Tensor.DType]
        INT32: _ClassVar[Tensor.DType]
        INT64: _ClassVar[Tensor.DType]
    DTYPE_UNSPECIFIED: Tensor.DType
    FLOAT32: Tensor.DType
    FLOAT64: Tensor.DType
    UINT8: Tensor.DType
    UINT16: Tensor.DType
    INT32: Tensor.DType
    INT64: Tensor.DType
    SHAPE_FIELD_NUMBER: _ClassVar[int]
    DTYPE_FIELD_NUMBER: _ClassVar[int]
    DATA_FIELD_NUMBER: _ClassVar[int]
    shape: _containers.RepeatedScalarFieldContainer[int]
    dtype: Tensor.DType
    data: bytes
    def __init__(self, shape: _Iterable[int] | None = ..., dtype: Tensor.DType | str | None = ..., data: bytes | None = ...) -> None: ...

class SlotSet(_message.Message):
    __slots__ = ("camera", "slots", "masks", "assignment")
    CAMERA_FIELD_NUMBER: _ClassVar[int]
    SLOTS_FIELD_NUMBER: _ClassVar[int]
    MASKS_FIELD_NUMBER: _ClassVar[int]
    ASSIGNMENT_FIELD_NUMBER: _ClassVar[int]
    camera: str
    slots: Tensor
    masks: Tensor
    assignment: Tensor
    def __init__(self, camera: str | None = ..., slots: Tensor | _Mapping | None = ..., masks: Tensor | _Mapping | None = ..., assignment: Tensor | _Mapping | None = ...) -> None: ...

class AffordancePrediction(_message.Message):
    __slots__ = ("camera", "slot_ids", "probabilities")
    CAMERA_FIELD_NUMBER: _ClassVar[int]
    SLOT_IDS_FIELD_NUMBER: _ClassVar[int]
    PROBABILITIES_FIELD_NUMBER: _ClassVar[int]
    camera: str
    slot_ids: Tensor
    probabilities: Tensor
    def __init__(self, camera: str | None = ..., slot_ids: Tensor | _Mapping | None = ..., probabilities: Tensor | _Mapping | None = ...) -> None: ...

class Latent(_message.Message):
    __slots__ = ("name", "mean", "logvar", "reconstruction")
    NAME_FIELD_NUMBER: _ClassVar[int]
    MEAN_FIELD_NUMBER: _ClassVar[int]
    LOGVAR_FIELD_NUMBER: _ClassVar[int]
    RECONSTRUCTION_FIELD_NUMBER: _ClassVar[int]
    name: str
    mean: Tensor
    logvar: Tensor
    reconstruction: Tensor
    def __init__(self, name: str | None = ..., mean: Tensor | _Mapping | None = ..., logvar: Tensor | _Mapping | None = ..., reconstruction: Tensor | _Mapping | None = ...) -> None: ...
