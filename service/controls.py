"""A stream's control messages, applied in order with its frames: ``reset``, ``config`` and the
end of the stream (``stop``, server drain, idle timeout).

``reset`` and ``config`` change the :class:`~service.stream.StreamState` between two frames
(``config`` is answered by ``configured``); the end answers ``stopped`` after a ``stop`` and closes
the socket with the code of its cause (1000, 1001 or 1000 after an ``idle_timeout`` error).
"""

from __future__ import annotations

import contextlib
import logging

from service.connection import Disconnected, SocketSession
from service.logs import log_event
from service.pipeline import Control
from service.protocol import (
    CalibrationConfigModel,
    CalibrationOption,
    ConfiguredMessage,
    IntrinsicsModel,
    StoppedMessage,
)
from service.registry import CLOSE_GOING_AWAY, CLOSE_NORMAL
from service.stream import UNSET, StreamState

logger = logging.getLogger("service.stream")


def apply_calibration_option(stream: StreamState, option: CalibrationOption) -> None:
    """A ``start``/``config`` message's ``calibration`` applied to the stream."""
    stream.configure_calibration(
        enabled=option.enabled,
        time_constant_frames=option.time_constant_frames,
        mount=None if option.mount is None else option.mount.to_prior(),
        edges=option.edges,
        motion=option.motion,
    )


def calibration_config(stream: StreamState) -> CalibrationConfigModel:
    """What ``configured`` says about the stream's calibration."""
    if stream.calibration is None:
        return CalibrationConfigModel(enabled=False)
    return CalibrationConfigModel(
        enabled=True,
        time_constant_frames=stream.calibration.params.time_constant_frames,
        edges=stream.edges,
        motion=stream.motion,
    )


async def apply_control(session: SocketSession, item: Control) -> bool:
    """Apply one control message in its place in the stream; True when the stream ends."""
    stream = session.require_stream()
    if item.kind == "reset":
        stream.reset()
        log_event(logger, "reset", stream_id=stream.stream_id, frame=stream.frames_received)
        return False
    if item.kind == "config" and item.config is not None:
        config = item.config
        fields = config.model_fields_set
        intrinsics = config.intrinsics.to_intrinsics() if config.intrinsics else None
        stream.configure(
            smoothing=config.smoothing
            if "smoothing" in fields and config.smoothing is not None
            else UNSET,
            intrinsics=intrinsics if "intrinsics" in fields else UNSET,
            drop_policy=config.drop_policy
            if "drop_policy" in fields and config.drop_policy is not None
            else UNSET,
        )
        if config.calibration is not None:
            apply_calibration_option(stream, config.calibration)
        await session.send(
            ConfiguredMessage(
                smoothing=stream.smoothing,
                intrinsics=IntrinsicsModel.of(stream.intrinsics) if stream.intrinsics else None,
                drop_policy=stream.drop_policy,
                calibration=calibration_config(stream),
            )
        )
        return False
    # end of stream
    if item.outcome == "stop":
        await session.send(
            StoppedMessage(
                frames=stream.frames_received,
                processed=stream.frames_processed,
                dropped=stream.dropped,
                errors=stream.errors,
            )
        )
        await session.close(CLOSE_NORMAL, "stopped")
    elif item.outcome == "drain":
        await session.close(CLOSE_GOING_AWAY, "server shutting down")
    elif item.outcome == "idle":
        with contextlib.suppress(Disconnected):
            await session.error(
                "idle_timeout",
                f"no message for {session.settings.idle_timeout_s:g} s; resume with the resume_token",
            )
        await session.close(CLOSE_NORMAL, "idle timeout")
    return True
