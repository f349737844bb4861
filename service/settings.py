"""The service's settings: one class, every field also from the environment as ``HORIZON_<NAME>``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from horizon.calibration import CalibrationParams
from horizon.smoothing import DEFAULT_SMOOTHING

DropPolicy = Literal["latest", "none"]

MIB = 1024 * 1024


class Settings(BaseSettings):
    """Settings of ``horizon serve``; e.g. ``HORIZON_MAX_STREAMS=16`` or ``HORIZON_API_KEYS=k1,k2``."""

    model_config = SettingsConfigDict(env_prefix="HORIZON_", extra="ignore")

    # -- model and runtime ------------------------------------------------------------------------
    model: Path = Field(
        default=Path("models/default.onnx"), description="ONNX model file (horizon export)"
    )
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    intra_op_threads: int = Field(
        default=0,
        ge=0,
        description="onnxruntime intra-op threads (0: onnxruntime's default, all cores)",
    )
    inter_op_threads: int = Field(default=1, ge=0, description="onnxruntime inter-op threads")
    inference_workers: int = Field(
        default=2,
        ge=1,
        description="threads calling the model at once, each on another stream's frame; with "
        "intra_op_threads 0 a call that runs alone uses all cores and the others run on a second "
        "session with cores / workers threads (2: bench/load.py measured more answered frames and "
        "fewer drops at 8 and 16 streams than 1, and no slower at 1 and 4; docs/load.md)",
    )
    intra_op_spinning: bool = Field(
        default=False,
        description="onnxruntime's intra-op threads spin-wait between calls (its own default); "
        "off here: bench/load.py measured 2.4x less server CPU per frame at 1 stream without it",
    )
    decode_threads: int = Field(default=2, ge=1, description="threads decoding and fitting images")
    decode_reduced: bool = Field(
        default=True,
        description="decode JPEGs at 1/2, 1/4 or 1/8 scale when the fit shrinks them that much, "
        "then resample once (false: full decode and the training pipeline's exact pixels)",
    )

    # -- micro-batching (cross-stream; see bench/service.py for the default) ----------------------
    micro_batching: bool = Field(
        default=False,
        description="run several streams' next frames in one model call; off by default: with "
        "the real model on 2 shared cores bench/load.py measured it no faster (docs/load.md)",
    )
    max_batch_size: int = Field(default=8, ge=1, description="largest micro-batch")
    batch_wait_ms: float = Field(
        default=0.0,
        ge=0.0,
        description="how long a micro-batch waits for more frames after the first (0: take what is queued)",
    )

    # -- streams ----------------------------------------------------------------------------------
    smoothing: float = Field(
        default=DEFAULT_SMOOTHING,
        gt=0.0,
        le=1.0,
        description="default smoothing alpha of a stream: the newest frame's weight once the "
        "warm-started average is 1/alpha frames long (horizon.smoothing.exponential_smoothing)",
    )
    drop_policy: DropPolicy = "latest"
    calibration: bool = Field(
        default=True,
        description="learn each stream's camera mount online and answer a calibrated line "
        "(horizon.calibration; a stream's start/config may turn it off)",
    )
    calibration_edges: bool = Field(
        default=True,
        description="turn each frame's line by the image's near-vertical edges before the mount "
        "estimate learns from it (horizon.edges; about 3-15 ms of the decode pool per frame; a "
        "stream's start/config may turn it off)",
    )
    calibration_motion: bool = Field(
        default=True,
        description="move each frame's line through its focus of expansion (the epipole of the "
        "stream's previous frame and this one) before the mount estimate learns from it "
        "(horizon.motion: the mount's pitch from the direction of travel; about 3-10 ms of "
        "server CPU per frame; a stream's start/config may turn it off)",
    )
    calibration_time_constant_frames: float = Field(
        default=CalibrationParams().time_constant_frames,
        ge=1.0,
        description="the mount estimate's memory in frames (chosen on the validation drives, "
        "docs/results/calibration/fit.py)",
    )
    max_in_flight: int = Field(
        default=2, ge=1, description="frames received but unanswered, per stream"
    )
    resume_ttl_s: float = Field(
        default=30.0, ge=0.0, description="how long a disconnected stream lives"
    )
    idle_timeout_s: float = Field(
        default=60.0, gt=0.0, description="close a stream silent this long"
    )
    max_streams: int = Field(default=64, ge=1, description="websocket streams connected at once")
    max_rest_in_flight: int = Field(
        default=32,
        ge=1,
        description="REST images processed at once; more are refused with 503 and Retry-After",
    )
    max_consecutive_errors: int = Field(
        default=32, ge=1, description="consecutive bad frames/messages before closing with 1008"
    )

    # -- limits and security ----------------------------------------------------------------------
    max_message_bytes: int = Field(default=8 * MIB, ge=1024, description="largest image or message")
    max_pixels: int = Field(
        default=7680 * 4320,
        ge=1,
        description="largest width x height, checked from the header before decoding",
    )
    api_keys: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="comma-separated API keys; empty: no authentication"
    )

    # -- operations -------------------------------------------------------------------------------
    log_level: str = "info"
    log_json: bool = True
    shutdown_grace_s: float = Field(
        default=10.0, ge=0.0, description="time to answer received frames"
    )

    @field_validator("api_keys", mode="before")
    @classmethod
    def _split_keys(cls, value: object) -> object:
        if isinstance(value, str):
            return [key.strip() for key in value.split(",") if key.strip()]
        return value

    def calibration_params(self) -> CalibrationParams:
        """The constants of the streams' mount estimator (used when ``calibration`` is on, or
        when a stream turns it on)."""
        return CalibrationParams(time_constant_frames=self.calibration_time_constant_frames)
