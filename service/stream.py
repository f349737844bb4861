"""One stream's state as a plain object: recurrent state, smoothing, intrinsics, counters.

The websocket handler only moves bytes; everything a stream *is* lives here, so tests drive it
without sockets (as openpilot's calibrationd is driven by synthetic message streams).

Definitions (conventions of :mod:`horizon.geometry`):

* **Frame numbers** count every binary message of the stream from 0, including frames that are later
  dropped or fail to decode, and continue across a resume.
* **Raw horizon**: the model's line in its input image, mapped back exactly into the sent image with
  ``fit.inverse(Horizon.from_normalized(omega, theta, input_width, input_height))``.
* **Smoothing**: a warm-started exponential moving average of the raw line's normalised form *in
  the sent image*, ``offset = (y_centre - H/2) / H`` and ``slope`` (radians):
  ``s_t = w_t x_t + (1 - w_t) s_(t-1)``, ``s_0 = x_0``, ``w_t = max(a, 1 / (t + 1))`` with ``a`` =
  ``smoothing`` (1.0 = off; default :data:`horizon.smoothing.DEFAULT_SMOOTHING`): a running mean
  of the frames since the start until it is ``1 / a`` frames long, then the exponential average
  (:func:`horizon.smoothing.smoothing_weight`, the same weights as ``horizon evaluate``'s smoothed
  rows). Normalising by the image height keeps the average meaningful if a stream changes
  resolution. ``reset`` restarts it with the recurrent state.
* **Calibration** (on by default): the stream's mount estimator (:mod:`horizon.calibration`) is
  fed every raw line as (roll, pitch) with the stream's intrinsics; its fused pose, drawn back as a
  line with the same intrinsics, is the **calibrated** line, and its mount (roll, pitch, their sds,
  the frames it rests on, ``calibrating``/``calibrated``) is reported with each answer. ``reset``
  returns it to its start point (a client-given mount, or level with a wide sd); a resumed stream
  keeps it; a frame that fails anywhere leaves it as it was.
* **Edges** (``calibration.edges``, on by default with calibration): the estimator is fed the raw
  line turned about the optical axis until the frame's near-vertical edges agree with it
  (:func:`horizon.edges.refine`, segments found on the decode pool), not the raw line itself; a
  frame with too few edges feeds the raw line. Answers carry ``edges``: the segments the frame's
  measurement rested on (0: too few). The raw and smoothed lines stay the network's.
* **Motion** (``calibration.motion``, on by default with calibration): that line is then moved up
  or down, its slope kept, through the frame's **focus of expansion**, the epipole of the
  stream's previous answered frame and this one (:func:`horizon.motion.epipole`, tracked in grey
  at most :data:`horizon.motion.WIDTH` wide, off the event loop): a car travels level on average,
  so the point lies on the horizon and reads the mount's pitch. A frame without one (the first,
  a still or turning camera, a jump) feeds the line unmoved. Answers carry ``motion``: whether
  the frame had one. The previous frame is kept with the stream's state: ``reset`` forgets it,
  a frame that fails does not replace it.
* **Input shape** (content-shaped models only, :class:`horizon.imaging.InputShape`): a stream has
  no shape until its first answered frame; that frame runs at its own choice
  (``InputShape.choose(W, H)``, a stretch filling the input) from a zero state of that shape, and
  the shape is committed together with the frame's answer (a frame that fails leaves the stream
  with no shape, as if it never came). Later frames run at the stream's shape: a frame of another
  size is letterboxed into it (``InputShape.fit_for_frame``), so the recurrent state keeps its
  shape. ``reset`` forgets the shape; the next frame chooses again. Answers carry ``input_size``.
  A fixed-shape model's stream never has a shape (:attr:`StreamState.input_shape` stays None).
* **Pose** comes from the smoothed line and the stream's intrinsics; without intrinsics the default is
  ``Intrinsics.default_for(W, H)``: square pixels, principal point at the image centre, 60 degrees
  horizontal field of view.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from horizon.calibration import (
    CalibratedPose,
    CalibrationError,
    CalibrationParams,
    CalibrationState,
    MountPrior,
    calibrated_line,
    step,
)
from horizon.edges import Segments, refine
from horizon.geometry import (
    FloatArray,
    GeometryError,
    Horizon,
    ImageFit,
    Intrinsics,
    Pose,
    up_from_horizon,
)
from horizon.motion import Epipole, epipole, through
from horizon.smoothing import DEFAULT_SMOOTHING, check_alpha, smoothing_weight
from service.engine import Engine, RecurrentState, Shape, StepResult, UInt8Image
from service.settings import DropPolicy


class _Unset:
    """Marks a :meth:`StreamState.configure` argument that was not given."""


UNSET = _Unset()


@dataclass(frozen=True)
class HorizonEstimate:
    """One frame's answer, in the pixels of the image that was sent.

    Attributes:
        frame: the frame number (see the module docstring).
        width, height: the sent image's size.
        raw: the model's line for this frame.
        smoothed: the stream's smoothed line after this frame.
        up: unit up vector (camera frame) from ``smoothed`` and ``intrinsics``.
        pose: roll and pitch from ``up``.
        intrinsics: the intrinsics used for the pose.
        calibrated: the calibrated line (None when calibration is off).
        mount: the mount estimate after this frame (None when calibration is off).
        input_size: the model input ``(width, height)`` the frame ran at (content-shaped models
            only; None for a fixed-shape model).
        edges: the near-vertical segments the mount's measurement rested on (0: too few, the raw
            line was fed); None when calibration or edges are off.
        motion: whether the mount's measurement went through the frame's focus of expansion;
            None when calibration or motion are off.
    """

    frame: int
    width: int
    height: int
    raw: Horizon
    smoothed: Horizon
    up: FloatArray
    pose: Pose
    intrinsics: Intrinsics
    calibrated: Horizon | None = None
    mount: CalibratedPose | None = None
    input_size: Shape | None = None
    edges: int | None = None
    motion: bool | None = None


class StreamState:
    """Everything one stream carries from frame to frame.

    Args:
        stream_id: the stream's public id.
        resume_token: the secret that lets a reconnecting client continue this stream.
        initial_state: the model's zero state (see :meth:`Engine.zero_state`); ``reset`` returns to it.
        smoothing: exponential smoothing alpha in (0, 1]; 1.0 = off.
        intrinsics: the camera's intrinsics in the sent image's pixels, or None for the default.
        drop_policy: ``"latest"`` or ``"none"`` (applied by the websocket handler).
        calibration: the mount estimator's constants, or None for calibration off.
        mount: a known mount to start the estimator from (None: level, wide sd).
        calibration_defaults: the constants a client's ``enabled: true`` starts from when
            ``calibration`` is None (default: ``calibration``, else :class:`CalibrationParams`).
        zero_state_at: for a content-shaped model, the zero state at an input shape
            (:meth:`Engine.zero_state`); None for a fixed-shape model.
        edges: turn each frame's line by its near-vertical edges before the mount estimate
            learns from it (used while calibration is on).
        motion: move each frame's line through its focus of expansion before the mount
            estimate learns from it (used while calibration is on).
    """

    def __init__(
        self,
        stream_id: str,
        resume_token: str,
        initial_state: RecurrentState,
        smoothing: float = DEFAULT_SMOOTHING,
        intrinsics: Intrinsics | None = None,
        drop_policy: DropPolicy = "latest",
        calibration: CalibrationParams | None = None,
        mount: MountPrior | None = None,
        calibration_defaults: CalibrationParams | None = None,
        zero_state_at: Callable[[Shape], RecurrentState] | None = None,
        edges: bool = True,
        motion: bool = True,
    ) -> None:
        self.stream_id = stream_id
        self.resume_token = resume_token
        self._initial = tuple(np.array(a, dtype=np.float32) for a in initial_state)
        self.recurrent: RecurrentState = tuple(a.copy() for a in self._initial)
        self.smoothing = check_alpha(smoothing)
        self.intrinsics = intrinsics
        self.drop_policy: DropPolicy = drop_policy
        self.frames_received = 0
        self.frames_processed = 0
        self.dropped = 0
        self.errors = 0
        self._smoothed: tuple[float, float] | None = None
        self._smoothed_frames = 0  # frames in the average since the start or the last reset
        self.calibration_defaults = calibration_defaults or calibration or CalibrationParams()
        self.calibration: CalibrationState | None = (
            None if calibration is None else CalibrationState.start(calibration, mount)
        )
        self.edges = edges
        self.motion = motion
        self._earlier: UInt8Image | None = None  # the last answered frame's grey (motion on)
        self._zero_state_at = zero_state_at
        self.input_shape: Shape | None = None  # committed with the first answered frame

    @classmethod
    def for_engine(
        cls, engine: Engine, stream_id: str, resume_token: str, **kwargs: Any
    ) -> StreamState:
        """A new stream of ``engine``'s model: its zero state, and for a content-shaped model the
        zero state at any shape (``kwargs`` as the constructor's)."""
        return cls(
            stream_id,
            resume_token,
            engine.zero_state(),
            zero_state_at=engine.zero_state if engine.content_shaped else None,
            **kwargs,
        )

    @property
    def uses_edges(self) -> bool:
        """True when the stream's frames need their segments (edges on, calibration on)."""
        return self.edges and self.calibration is not None

    @property
    def uses_motion(self) -> bool:
        """True when the stream's frames need their grey frame (motion on, calibration on)."""
        return self.motion and self.calibration is not None

    def epipole_for(self, grey: UInt8Image | None) -> Epipole | None:
        """The focus of expansion from the stream's last answered frame to ``grey`` (a frame's
        :attr:`PreparedFrame.motion`), in ``grey``'s pixels; None when motion is off, either frame
        is missing, their sizes differ or the frames cannot show one. Changes nothing, so the
        service runs it off the event loop."""
        earlier = self._earlier
        if not self.uses_motion or grey is None or earlier is None or earlier.shape != grey.shape:
            return None
        return epipole(earlier, grey)

    @property
    def content_shaped(self) -> bool:
        """True for a stream of a content-shaped model (its input shape is its own)."""
        return self._zero_state_at is not None

    def state_for(self, shape: Shape) -> RecurrentState:
        """The recurrent state to step a frame fitted into ``shape`` with: the stream's own, or
        zeros at ``shape`` for a content-shaped stream whose shape is not (yet) ``shape``."""
        if self._zero_state_at is None or shape == self.input_shape:
            return self.recurrent
        return self._zero_state_at(shape)

    # -- counters ---------------------------------------------------------------------------------
    def next_frame(self) -> int:
        """Number the next received frame."""
        frame = self.frames_received
        self.frames_received += 1
        return frame

    def record_drop(self) -> None:
        self.dropped += 1

    def record_error(self) -> None:
        self.errors += 1

    # -- control ----------------------------------------------------------------------------------
    def reset(self) -> None:
        """Zero the recurrent state, forget the smoothed line and the input shape (the next frame
        chooses it again; frame numbers continue)."""
        self.recurrent = tuple(a.copy() for a in self._initial)
        self.input_shape = None
        self._smoothed = None
        self._smoothed_frames = 0
        self._earlier = None
        if self.calibration is not None:
            self.calibration = self.calibration.reset()

    def configure_calibration(
        self,
        enabled: bool | None = None,
        time_constant_frames: float | None = None,
        mount: MountPrior | None = None,
        edges: bool | None = None,
        motion: bool | None = None,
    ) -> None:
        """Turn calibration on (``enabled=True``, from its start point) or off, change its time
        constant (the learnt mount is kept), start it again from a known ``mount`` or turn its
        edges or motion on or off; None leaves a part as it is, and a stream with calibration off
        stays off unless ``enabled`` is True.

        Raises:
            CalibrationError: a time constant below 1 frame.
        """
        current = self.calibration
        params = current.params if current is not None else self.calibration_defaults
        if time_constant_frames is not None:  # raises before anything changes
            params = replace(params, time_constant_frames=float(time_constant_frames))
        if edges is not None:
            self.edges = edges
        if motion is not None:
            self.motion = motion
        if enabled is False or (current is None and not enabled):
            self.calibration = None
        elif current is None or mount is not None:
            self.calibration = CalibrationState.start(params, mount)
        else:
            self.calibration = replace(current, params=params)
        if not self.uses_motion:
            self._earlier = None

    def configure(
        self,
        smoothing: float | _Unset = UNSET,
        intrinsics: Intrinsics | _Unset | None = UNSET,
        drop_policy: DropPolicy | _Unset = UNSET,
    ) -> None:
        """Change settings for the frames that follow; ``intrinsics=None`` returns to the default."""
        if not isinstance(smoothing, _Unset):
            self.smoothing = check_alpha(smoothing)
        if not isinstance(intrinsics, _Unset):
            self.intrinsics = intrinsics
        if not isinstance(drop_policy, _Unset):
            self.drop_policy = drop_policy

    def intrinsics_for(self, width: float, height: float) -> Intrinsics:
        """The stream's intrinsics, or the documented default for an image of this size."""
        return self.intrinsics or Intrinsics.default_for(width, height)

    # -- the estimator ----------------------------------------------------------------------------
    def observe(
        self,
        frame: int,
        fit: ImageFit,
        result: StepResult,
        segments: Segments | None = None,
        grey: UInt8Image | None = None,
        point: Epipole | None = None,
    ) -> HorizonEstimate:
        """Fold one model step into the stream and return the frame's answer.

        Nothing changes when this raises, so a bad output leaves the stream as it was. A
        content-shaped stream commits its input shape (``fit``'s canvas) here, with the answer.

        Args:
            frame: the frame's number.
            fit: how the sent image was fitted to the model input.
            result: the model's output for the fitted image with :meth:`state_for` its shape as
                state.
            segments: the sent image's line segments (:func:`horizon.edges.find_segments`, in
                its pixels), used when :attr:`uses_edges`; None feeds the raw line.
            grey: the frame's grey frame (:attr:`PreparedFrame.motion`), kept for the next
                frame's epipole when :attr:`uses_motion`.
            point: the frame's focus of expansion in ``grey``'s pixels (:meth:`epipole_for`),
                used when :attr:`uses_motion`; None feeds the line unmoved.

        Raises:
            GeometryError: the model's output is not finite or gives a vertical line.
        """
        in_w, in_h = fit.dst_width, fit.dst_height
        width, height = fit.src_width, fit.src_height
        raw = fit.inverse(Horizon.from_normalized(result.offset, result.slope, in_w, in_h))
        current = (raw.offset, raw.slope)
        if self._smoothed is None:
            smoothed_form = current
        else:
            a = smoothing_weight(self.smoothing, self._smoothed_frames)
            smoothed_form = (
                a * current[0] + (1.0 - a) * self._smoothed[0],
                a * current[1] + (1.0 - a) * self._smoothed[1],
            )
        smoothed = Horizon.from_normalized(*smoothed_form, width, height)
        intrinsics = self.intrinsics_for(width, height)
        up = up_from_horizon(smoothed, intrinsics)
        pose = Pose.from_up(up)
        for array in result.state:
            if not np.all(np.isfinite(array)):
                raise GeometryError("the model returned a non-finite recurrent state")
        calibration, mount, calibrated, edges = self.calibration, None, None, None
        moved: bool | None = None
        if calibration is not None:
            line = raw
            if self.edges and segments is not None:
                turn = refine(raw, intrinsics, segments)
                line, edges = turn.horizon, turn.segments
            if self.motion:
                moved = point is not None and grey is not None
                if point is not None and grey is not None:
                    sent = point.scaled(width / grey.shape[1], height / grey.shape[0])
                    line = through(line, sent.x, sent.y)
            measured = Pose.from_up(up_from_horizon(line, intrinsics))
            try:
                calibration, mount = step(calibration, measured.roll_deg, measured.pitch_deg)
            except CalibrationError as exc:
                raise GeometryError(str(exc)) from exc
            calibrated = calibrated_line(mount, intrinsics, width, height)
        # Commit only now: every step above may raise.
        self.recurrent = result.state
        self._smoothed = smoothed_form
        self._smoothed_frames += 1
        self.calibration = calibration
        self._earlier = grey if self.uses_motion else None
        self.frames_processed += 1
        input_size: Shape | None = None
        if self.content_shaped:
            input_size = (int(in_w), int(in_h))
            self.input_shape = input_size
        return HorizonEstimate(
            frame,
            int(width),
            int(height),
            raw,
            smoothed,
            up,
            pose,
            intrinsics,
            calibrated,
            mount,
            input_size,
            edges,
            moved,
        )


def process_frame(engine: Engine, stream: StreamState, rgb: UInt8Image) -> HorizonEstimate:
    """Run one decoded RGB frame through ``stream`` synchronously (no server, no event loop).

    This is the whole per-frame path of the service minus the transport: tests and offline tools
    use it to get exactly the numbers a websocket client would get.

    Raises:
        ValueError: a content-shaped ``engine`` with a stream not made for it
            (:meth:`StreamState.for_engine` makes one).
    """
    if engine.content_shaped and not stream.content_shaped:
        raise ValueError(
            f"{engine.path} is content-shaped: make the stream with StreamState.for_engine(engine, "
            "...) (or pass zero_state_at=engine.zero_state)"
        )
    prepared = engine.prepare(
        rgb, shape=stream.input_shape, edges=stream.uses_edges, motion=stream.uses_motion
    )
    frame = stream.next_frame()
    (result,) = engine.run([prepared.image], [stream.state_for(prepared.input_size)])
    point = stream.epipole_for(prepared.motion)
    segments = prepared.find_segments()  # None unless prepared with the stream's edges
    return stream.observe(frame, prepared.fit, result, segments, prepared.motion, point)
