"""The wire format: pydantic models of every websocket message and REST body.

Client -> server (text frames, JSON): ``start``, ``meta``, ``reset``, ``config``, ``stop``; binary
frames are encoded images. Server -> client: ``started``, ``horizon``, ``dropped``, ``configured``,
``error``, ``stopped``. Lines ``H`` are in the pixels of the image that was sent
(:mod:`horizon.geometry` conventions): ``left = [0, y_left]``, ``right = [W, y_right]``, ``line`` the
paper's ``[sin t, cos t, -(W/2) sin t - omega cos t]``, ``offset_px`` = the line's y at the centre
column minus ``H/2`` (positive below the centre), ``slope_deg`` = ``degrees(theta)`` (positive when
the line rises to the right).

Calibration (:mod:`horizon.calibration`, on by default): ``start`` and ``config`` may carry
``"calibration": {"enabled": bool, "time_constant_frames": float, "mount": {"roll_deg", "pitch_deg",
"sd_deg"}}`` (every part optional); each ``horizon`` answer then carries ``calibrated`` (a line ``H``,
the fused estimate) and ``mount`` (the mount estimate after the frame). REST answers have neither.

Content-shaped models (metadata ``input_shape``): ``horizon`` answers and REST answers carry
``input_size: [w, h]``, the model input the frame ran at (the stream's shape, chosen at its first
answered frame); ``started.model.metadata.input_shape`` states the rule. Fixed-shape models' messages
have neither, byte for byte as before.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter

from horizon.calibration import CalibratedPose, CalibrationStatus, MountPrior
from horizon.geometry import Horizon, Intrinsics
from service.settings import DropPolicy
from service.stream import HorizonEstimate

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
StreamId = Annotated[str, Field(min_length=1, max_length=128, pattern=r"^[A-Za-z0-9._:-]+$")]
Smoothing = Annotated[
    float,
    Field(
        gt=0.0,
        le=1.0,
        description="smoothing alpha: the newest frame's weight once the warm-started exponential "
        "average is 1/alpha frames long; 1 = off",
    ),
]


# -- client -> server -----------------------------------------------------------------------------
class IntrinsicsModel(BaseModel):
    """Pinhole intrinsics in the sent image's pixels."""

    model_config = ConfigDict(extra="forbid")

    fx: Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
    fy: Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
    cx: FiniteFloat
    cy: FiniteFloat

    def to_intrinsics(self) -> Intrinsics:
        return Intrinsics(self.fx, self.fy, self.cx, self.cy)

    @classmethod
    def of(cls, intrinsics: Intrinsics) -> IntrinsicsModel:
        return cls(fx=intrinsics.fx, fy=intrinsics.fy, cx=intrinsics.cx, cy=intrinsics.cy)


class MountModel(BaseModel):
    """A known mount to start the estimator from (degrees, :mod:`horizon.geometry` signs)."""

    model_config = ConfigDict(extra="forbid")

    roll_deg: Annotated[float, Field(gt=-90.0, lt=90.0, allow_inf_nan=False)] = 0.0
    pitch_deg: Annotated[float, Field(gt=-90.0, lt=90.0, allow_inf_nan=False)] = 0.0
    sd_deg: Annotated[float, Field(gt=0.0, le=90.0, allow_inf_nan=False)] = 1.0

    def to_prior(self) -> MountPrior:
        return MountPrior(self.roll_deg, self.pitch_deg, self.sd_deg)


class CalibrationOption(BaseModel):
    """``calibration`` of ``start``/``config``: on or off, the mount's time constant (frames), a
    known mount to start from (restarts the estimate), whether the image's near-vertical edges
    turn each frame's line before the mount learns from it (:mod:`horizon.edges`), and whether
    the line then goes through the frame's focus of expansion (:mod:`horizon.motion`)."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool | None = None
    time_constant_frames: Annotated[float, Field(ge=1.0, le=1e6, allow_inf_nan=False)] | None = None
    mount: MountModel | None = None
    edges: bool | None = None
    motion: bool | None = None


class StartMessage(BaseModel):
    """Optional first message; ``stream_id`` + ``resume_token`` resume a disconnected stream."""

    type: Literal["start"]
    stream_id: StreamId | None = None
    resume_token: str | None = Field(default=None, max_length=256)
    intrinsics: IntrinsicsModel | None = None
    smoothing: Smoothing | None = None
    drop_policy: DropPolicy | None = None
    calibration: CalibrationOption | None = None


class MetaMessage(BaseModel):
    """Tags the next binary frame; ``seq`` and ``timestamp`` are echoed in its answer."""

    type: Literal["meta"]
    seq: Any = None
    timestamp: Any = None


class ResetMessage(BaseModel):
    """Zero the stream's recurrent state and smoothing before the next frame."""

    type: Literal["reset"]


class ConfigMessage(BaseModel):
    """Change smoothing, intrinsics (``null``: back to the default), drop policy or calibration."""

    type: Literal["config"]
    smoothing: Smoothing | None = None
    intrinsics: IntrinsicsModel | None = None
    drop_policy: DropPolicy | None = None
    calibration: CalibrationOption | None = None


class StopMessage(BaseModel):
    """Finish the frames already sent, answer ``stopped``, close with 1000."""

    type: Literal["stop"]


ClientMessage = Annotated[
    StartMessage | MetaMessage | ResetMessage | ConfigMessage | StopMessage,
    Field(discriminator="type"),
]
CLIENT_MESSAGE: TypeAdapter[
    StartMessage | MetaMessage | ResetMessage | ConfigMessage | StopMessage
] = TypeAdapter(ClientMessage)


# -- server -> client -----------------------------------------------------------------------------
class HorizonModel(BaseModel):
    """A horizon line ``H`` in the sent image's pixels (see the module docstring)."""

    left: tuple[float, float]
    right: tuple[float, float]
    line: tuple[float, float, float]
    offset_px: float
    slope_deg: float

    @classmethod
    def of(cls, horizon: Horizon) -> HorizonModel:
        a, b, c = (float(v) for v in horizon.line())
        return cls(
            left=(0.0, horizon.y_left),
            right=(horizon.width, horizon.y_right),
            line=(a, b, c),
            offset_px=horizon.omega - horizon.height / 2.0,
            slope_deg=math.degrees(horizon.theta),
        )


class PoseModel(BaseModel):
    """Camera pose from the smoothed line: unit up vector (camera frame), roll and pitch."""

    up: tuple[float, float, float]
    roll_deg: float
    pitch_deg: float


class MountEstimateModel(BaseModel):
    """The stream's mount estimate after a frame: roll and pitch (degrees), their sds, the frames
    it rests on, and ``calibrating`` / ``calibrated`` (both sds under 0.5 degrees)."""

    roll_deg: float
    pitch_deg: float
    roll_sd_deg: float
    pitch_sd_deg: float
    frames: int
    status: CalibrationStatus

    @classmethod
    def of(cls, pose: CalibratedPose) -> MountEstimateModel:
        return cls(
            roll_deg=pose.mount_roll_deg,
            pitch_deg=pose.mount_pitch_deg,
            roll_sd_deg=pose.mount_roll_sd_deg,
            pitch_sd_deg=pose.mount_pitch_sd_deg,
            frames=pose.frames,
            status=pose.status,
        )


class ModelInfo(BaseModel):
    """What the service knows about its model (``GET /v1/models``, ``started.model``)."""

    model_config = ConfigDict(protected_namespaces=())

    name: str
    file: str
    sha256: str
    preset: str
    version: str
    input_width: int
    input_height: int
    fit: str
    temporal: bool
    max_batch_size: int | None
    metadata: dict[str, Any]


class StartedMessage(BaseModel):
    type: Literal["started"] = "started"
    stream_id: str
    resume_token: str
    resumed: bool
    next_frame: int
    model: ModelInfo


class TimingsModel(BaseModel):
    """Where a frame's ``latency_ms`` went on the server: consecutive parts that add up to it.

    ``queued``: from its arrival until the stream's processor took it (the stream's previous frame
    was still being answered); ``decode``: decoding and fitting it on the decode pool (including
    waiting for a pool thread); ``model``: waiting for and running the model step (micro-batched
    with other streams' frames), the frame's segments and epipole found beside it; ``answer``: folding the output into the stream and building the
    answer.
    """

    queued: float
    decode: float
    model: float
    answer: float


class HorizonMessage(BaseModel):
    """One frame's answer."""

    type: Literal["horizon"] = "horizon"
    frame: int
    seq: Any = None
    timestamp: Any = None
    image_size: tuple[int, int]
    input_size: tuple[int, int] | None = None
    horizon: HorizonModel
    smoothed: HorizonModel
    calibrated: HorizonModel | None = None
    mount: MountEstimateModel | None = None
    edges: int | None = None
    motion: bool | None = None
    pose: PoseModel
    latency_ms: float
    timings_ms: TimingsModel | None = None
    dropped: int


class DroppedMessage(BaseModel):
    type: Literal["dropped"] = "dropped"
    frame: int
    seq: Any = None


class CalibrationConfigModel(BaseModel):
    """A stream's calibration settings (``configured.calibration``)."""

    enabled: bool
    time_constant_frames: float | None = None
    edges: bool | None = None
    motion: bool | None = None


class ConfiguredMessage(BaseModel):
    type: Literal["configured"] = "configured"
    smoothing: float
    intrinsics: IntrinsicsModel | None
    drop_policy: DropPolicy
    calibration: CalibrationConfigModel | None = None


class ErrorMessage(BaseModel):
    type: Literal["error"] = "error"
    code: str
    message: str
    frame: int | None = None


class StoppedMessage(BaseModel):
    type: Literal["stopped"] = "stopped"
    frames: int
    processed: int
    dropped: int
    errors: int


# -- REST -----------------------------------------------------------------------------------------
class HorizonResponse(BaseModel):
    """``POST /v1/horizon``: one image, the model from a zero state (a content-shaped model at the
    image's own shape, ``input_size``)."""

    image_size: tuple[int, int]
    input_size: tuple[int, int] | None = None
    horizon: HorizonModel
    pose: PoseModel
    latency_ms: float


class ErrorDetail(BaseModel):
    code: str
    message: str


class ErrorResponse(BaseModel):
    error: ErrorDetail


def pose_model(estimate: HorizonEstimate) -> PoseModel:
    x, y, z = (float(v) for v in estimate.up)
    return PoseModel(
        up=(x, y, z), roll_deg=estimate.pose.roll_deg, pitch_deg=estimate.pose.pitch_deg
    )


def horizon_message(
    estimate: HorizonEstimate,
    latency_ms: float,
    dropped: int,
    seq: Any = None,
    timestamp: Any = None,
    timings_ms: TimingsModel | None = None,
) -> HorizonMessage:
    return HorizonMessage(
        frame=estimate.frame,
        seq=seq,
        timestamp=timestamp,
        image_size=(estimate.width, estimate.height),
        input_size=estimate.input_size,
        horizon=HorizonModel.of(estimate.raw),
        smoothed=HorizonModel.of(estimate.smoothed),
        calibrated=None if estimate.calibrated is None else HorizonModel.of(estimate.calibrated),
        mount=None if estimate.mount is None else MountEstimateModel.of(estimate.mount),
        edges=estimate.edges,
        motion=estimate.motion,
        pose=pose_model(estimate),
        latency_ms=latency_ms,
        timings_ms=timings_ms,
        dropped=dropped,
    )


def to_text(message: BaseModel) -> str:
    """Serialise an outgoing message; unset optional tags (``seq``, ``timestamp``, ``frame``) are left out."""
    return message.model_dump_json(exclude_none=True)
