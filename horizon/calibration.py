"""A stream learns its camera: an online estimate of the mount, fused with the network's lines.

Numpy only and pure values (the service imports it): :func:`step` takes a :class:`CalibrationState`
and one frame's measured roll and pitch and returns a *new* state and the frame's
:class:`CalibratedPose`; nothing is changed in place, so a caller commits the new state only when
the whole frame succeeded.

Model (per angle, roll and pitch independently, in degrees; signs of :mod:`horizon.geometry`). The
network's line is turned into the camera's up vector with the stream's intrinsics, and that into
(roll, pitch), so the filter does not depend on the image's size or crop. Each frame's measurement

    z_t = m_t + d_t + v_t

is the sum of the **mount** ``m`` (a random walk with a tiny process variance ``q``: the camera's
fixed orientation on the car, learnt over about ``time_constant_frames`` frames), the **road's
deviation** ``d`` (an AR(1) process, ``d_t = phi d_(t-1) + w_t`` with ``phi = exp(-1 / tau)`` and
stationary sd ``s``: the car pitching and rolling on the road) and the network's error ``v`` (an
AR(1) process of sd ``r`` plus a small white part, heavier in the first frames of a stream while
the network's recurrent state warms up). A three-state Kalman filter estimates ``(m, d, v)``; the
**calibrated** pose is ``m + d``, the filter's estimate of the camera's true pose in this frame.

Robust update (a frame the network gets badly wrong must not move a learnt mount): the innovation
``y`` is normalised by its predicted sd; beyond ``huber_sd`` its weight falls as ``huber_sd / |u|``
(Huber), beyond ``gate_sd`` the frame is rejected once ``gate_after_frames`` frames were accepted,
and the mount moves by at most ``max_step_sd`` of its own sd per frame (after those frames too).
After ``reopen_after_frames`` consecutive rejected frames the mount is re-opened (its sd back to
the prior's): the camera was moved.

Status: ``"calibrated"`` once both mount sds are below ``calibrated_sd_deg``, else
``"calibrating"``. Optionally (``blend_until_calibrated``) the calibrated pose is pulled toward the
measurement until then, in proportion to how unsure the mount is (:func:`blend`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from horizon.geometry import (
    FloatArray,
    Horizon,
    Intrinsics,
    Pose,
    horizon_from_pose,
    pose_from_horizon,
)

CalibrationStatus = Literal["calibrating", "calibrated"]


class CalibrationError(ValueError):
    """A calibration parameter or measurement outside its range (the message names it)."""


@dataclass(frozen=True)
class CalibrationParams:
    """Every number of the mount estimator, with where it comes from.

    Attributes:
        time_constant_frames: the mount's memory: its steady-state gain is about
            ``1 / time_constant_frames`` (200, chosen from 50/100/200 on the validation drives
            0013 and 04, as recorded and re-mounted: docs/results/calibration/fit.py; 100 scored
            within 0.02 points).
        road_roll_sd_deg, road_roll_tau_frames: the road's roll deviation (stationary sd, AR(1)
            time constant in frames at 10 Hz), fitted to the 591 OXTS packets of the recorded KITTI
            drives 0009 and 0013 (docs/results/probes/road_motion.py: 0.77 deg, 80 frames; drive
            0005 is report-only and not used).
        road_pitch_sd_deg, road_pitch_tau_frames: the same for pitch (0.22 deg, 9.9 frames).
        noise_roll_sd_deg, noise_pitch_sd_deg: the served default's per-frame error around its
            per-sequence mean on the validation drives 0013 and 04 as recorded (0.70 and 0.60 deg;
            docs/results/calibration/fit.py, from ``horizon evaluate``'s per_frame.csv, poses with
            the service's default intrinsics).
        noise_roll_tau_frames, noise_pitch_tau_frames: the AR(1) time constant of that error (2,
            chosen from 0.3 (white), 2 and 6.5 on the validation sets; its lag-1 fit there is
            5.5 and 7.7 frames).
        prior_sd_deg: the mount's sd before any frame (no known mount); the prior mean is level.
        huber_sd: innovations beyond this many predicted sds lose weight (Huber).
        gate_sd: innovations beyond this many predicted sds are rejected ...
        gate_after_frames: ... once this many frames were accepted (before, every frame counts).
        max_step_sd: the most the mount moves in one frame, in units of its sd (after
            ``gate_after_frames``).
        reopen_after_frames: consecutive rejected frames after which the mount is re-opened.
        calibrated_sd_deg: both mount sds below this: ``"calibrated"``.
        warmup_var_factor, warmup_frames: the network's first frames after a (re)start, before its
            recurrent state has warmed up, count as noisier: the error variance of frame ``t``
            grows by ``warmup_var_factor * exp(-t / warmup_frames)`` times its own (16 over 5
            frames, chosen from 0, 4 and 16 on the validation sets; 0: off).
        blend_until_calibrated: until an angle's mount sd is below ``calibrated_sd_deg``, pull
            its calibrated value toward the measurement (:func:`blend`); off by default (it lost
            on the validation sets, docs/results/calibration/fit.py).
    """

    time_constant_frames: float = 200.0
    road_roll_sd_deg: float = 0.77
    road_roll_tau_frames: float = 80.0
    road_pitch_sd_deg: float = 0.22
    road_pitch_tau_frames: float = 9.9
    noise_roll_sd_deg: float = 0.70
    noise_pitch_sd_deg: float = 0.60
    noise_roll_tau_frames: float = 2.0
    noise_pitch_tau_frames: float = 2.0
    prior_sd_deg: float = 10.0
    huber_sd: float = 2.0
    gate_sd: float = 5.0
    gate_after_frames: int = 10
    max_step_sd: float = 0.5
    reopen_after_frames: int = 100
    calibrated_sd_deg: float = 0.5
    blend_until_calibrated: bool = False
    warmup_var_factor: float = 16.0
    warmup_frames: float = 5.0

    def __post_init__(self) -> None:
        positive = {
            "time_constant_frames": self.time_constant_frames,
            "road_roll_tau_frames": self.road_roll_tau_frames,
            "road_pitch_tau_frames": self.road_pitch_tau_frames,
            "noise_roll_sd_deg": self.noise_roll_sd_deg,
            "noise_pitch_sd_deg": self.noise_pitch_sd_deg,
            "noise_roll_tau_frames": self.noise_roll_tau_frames,
            "noise_pitch_tau_frames": self.noise_pitch_tau_frames,
            "prior_sd_deg": self.prior_sd_deg,
            "huber_sd": self.huber_sd,
            "gate_sd": self.gate_sd,
            "max_step_sd": self.max_step_sd,
            "calibrated_sd_deg": self.calibrated_sd_deg,
            "warmup_frames": self.warmup_frames,
        }
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise CalibrationError(f"calibration {name} must be positive, got {value}")
        for name, value in {
            "road_roll_sd_deg": self.road_roll_sd_deg,
            "road_pitch_sd_deg": self.road_pitch_sd_deg,
            "warmup_var_factor": self.warmup_var_factor,
        }.items():
            if not (math.isfinite(value) and value >= 0):
                raise CalibrationError(f"calibration {name} must be >= 0, got {value}")
        if self.time_constant_frames < 1:
            raise CalibrationError(
                f"calibration time_constant_frames must be >= 1, got {self.time_constant_frames}"
            )
        if self.gate_sd < self.huber_sd:
            raise CalibrationError(
                f"calibration gate_sd ({self.gate_sd}) must be >= huber_sd ({self.huber_sd})"
            )
        if self.gate_after_frames < 0 or self.reopen_after_frames < 1:
            raise CalibrationError(
                "calibration gate_after_frames must be >= 0 and reopen_after_frames >= 1, got "
                f"{self.gate_after_frames} and {self.reopen_after_frames}"
            )

    def angle(self, which: int) -> AngleModel:
        """The model of roll (``which = 0``) or pitch (``1``)."""
        if which == 0:
            road, road_tau = self.road_roll_sd_deg, self.road_roll_tau_frames
            noise, noise_tau = self.noise_roll_sd_deg, self.noise_roll_tau_frames
        else:
            road, road_tau = self.road_pitch_sd_deg, self.road_pitch_tau_frames
            noise, noise_tau = self.noise_pitch_sd_deg, self.noise_pitch_tau_frames
        # A random walk seen through noise of variance R has steady-state gain ~ sqrt(q / R):
        # q = R / T^2 gives the gain 1 / T, a memory of T frames.
        innovation_var = road**2 + noise**2
        return AngleModel(
            road_phi=math.exp(-1.0 / road_tau),
            road_var=road**2,
            noise_phi=math.exp(-1.0 / noise_tau),
            noise_var=noise**2 * (1.0 - WHITE_SHARE),
            white_var=noise**2 * WHITE_SHARE,
            mount_process_var=innovation_var / self.time_constant_frames**2,
        )


#: The share of the network's error variance taken as white (the rest is its AR(1) part); a small
#: white part keeps the innovation variance away from zero.
WHITE_SHARE = 0.1


@dataclass(frozen=True)
class AngleModel:
    """One angle's filter constants (derived from :class:`CalibrationParams`): AR(1) coefficients
    and stationary variances of the road and of the network's correlated error, the white part of
    the error, and the mount's random-walk variance per frame (deg^2)."""

    road_phi: float
    road_var: float
    noise_phi: float
    noise_var: float
    white_var: float
    mount_process_var: float


@dataclass(frozen=True)
class AngleState:
    """One angle's estimate: ``mean = (mount, road, network error)`` in degrees and its 3x3
    covariance (deg^2, row-major)."""

    mean: tuple[float, float, float]
    cov: tuple[float, ...]

    @classmethod
    def start(cls, mount: float, mount_sd: float, road_sd: float, noise_sd: float) -> AngleState:
        cov = np.diag([mount_sd**2, road_sd**2, noise_sd**2])
        return cls((mount, 0.0, 0.0), tuple(float(v) for v in cov.ravel()))

    @property
    def mount(self) -> float:
        return self.mean[0]

    @property
    def road(self) -> float:
        return self.mean[1]

    @property
    def mount_sd(self) -> float:
        return math.sqrt(max(self.cov[0], 0.0))

    def arrays(self) -> tuple[FloatArray, FloatArray]:
        return np.array(self.mean, dtype=np.float64), np.array(self.cov).reshape(3, 3)

    @classmethod
    def of(cls, mean: FloatArray, cov: FloatArray) -> AngleState:
        sym = 0.5 * (cov + cov.T)
        m0, m1, m2 = mean.tolist()
        return cls((m0, m1, m2), tuple(sym.ravel().tolist()))


@dataclass(frozen=True)
class MountPrior:
    """A known mount to start from (degrees; signs of :mod:`horizon.geometry`)."""

    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    sd_deg: float = 10.0

    def __post_init__(self) -> None:
        for name, value in (("roll_deg", self.roll_deg), ("pitch_deg", self.pitch_deg)):
            if not (math.isfinite(value) and abs(value) < 90):
                raise CalibrationError(f"mount {name} must be finite and within +-90, got {value}")
        if not (math.isfinite(self.sd_deg) and self.sd_deg > 0):
            raise CalibrationError(f"mount sd_deg must be positive, got {self.sd_deg}")


@dataclass(frozen=True)
class CalibrationState:
    """Everything the estimator carries from frame to frame.

    Attributes:
        params: the estimator's constants.
        prior: where it started (``reset`` returns here; re-opening takes its sd).
        roll, pitch: the two angles' estimates.
        frames: frames accepted since the start (or the last re-opening).
        gated_run: consecutive rejected frames.
    """

    params: CalibrationParams
    prior: MountPrior
    roll: AngleState
    pitch: AngleState
    frames: int = 0
    gated_run: int = 0

    @classmethod
    def start(
        cls, params: CalibrationParams | None = None, prior: MountPrior | None = None
    ) -> CalibrationState:
        """A fresh estimator: the mount at ``prior`` (level, sd ``params.prior_sd_deg`` if None),
        the road at rest."""
        params = params or CalibrationParams()
        prior = prior or MountPrior(sd_deg=params.prior_sd_deg)
        roll, pitch = (
            AngleState.start(
                mount, prior.sd_deg, math.sqrt(model.road_var), math.sqrt(model.noise_var)
            )
            for mount, model in (
                (prior.roll_deg, params.angle(0)),
                (prior.pitch_deg, params.angle(1)),
            )
        )
        return cls(params, prior, roll, pitch)

    def reset(self) -> CalibrationState:
        """Back to the start point (the same parameters and prior)."""
        return CalibrationState.start(self.params, self.prior)

    @property
    def status(self) -> CalibrationStatus:
        limit = self.params.calibrated_sd_deg
        if self.frames and self.roll.mount_sd < limit and self.pitch.mount_sd < limit:
            return "calibrated"
        return "calibrating"


@dataclass(frozen=True)
class CalibratedPose:
    """One frame's fused estimate (degrees).

    Attributes:
        roll_deg, pitch_deg: the calibrated pose (mount + road deviation, see ``blend``).
        mount_roll_deg, mount_pitch_deg: the mount after this frame.
        mount_roll_sd_deg, mount_pitch_sd_deg: their sds.
        frames: frames the mount rests on.
        status: ``"calibrating"`` or ``"calibrated"``.
        accepted: False when this frame was rejected by the gate.
    """

    roll_deg: float
    pitch_deg: float
    mount_roll_deg: float
    mount_pitch_deg: float
    mount_roll_sd_deg: float
    mount_pitch_sd_deg: float
    frames: int
    status: CalibrationStatus
    accepted: bool


_H = np.array([1.0, 1.0, 1.0])


def _predict(state: AngleState, model: AngleModel) -> AngleState:
    x, p = state.arrays()
    f = np.array([1.0, model.road_phi, model.noise_phi])  # the transition is diagonal
    q = np.array(
        [
            model.mount_process_var,
            model.road_var * (1.0 - model.road_phi**2),
            model.noise_var * (1.0 - model.noise_phi**2),
        ]
    )
    return AngleState.of(f * x, p * np.outer(f, f) + np.diag(q))


def _update(
    prior: AngleState,
    model: AngleModel,
    measured: float,
    params: CalibrationParams,
    robust: bool,
    frames: int,
) -> tuple[AngleState, bool]:
    """One angle's measurement update; returns the posterior and whether the frame was accepted."""
    x, p = prior.arrays()
    innovation = measured - float(_H @ x)
    ph = p @ _H
    white_var = model.white_var + params.warmup_var_factor * (
        model.noise_var + model.white_var
    ) * math.exp(-frames / params.warmup_frames)
    s = float(_H @ ph) + white_var
    u = abs(innovation) / math.sqrt(s)
    if robust and u > params.gate_sd:
        return prior, False
    if u > params.huber_sd:
        # Huber: the innovation's weight falls to huber / |u|, i.e. its variance grows by |u| / huber.
        s *= u / params.huber_sd
    gain = ph / s
    correction = gain * innovation
    if robust:
        limit = params.max_step_sd * prior.mount_sd
        correction[0] = max(-limit, min(limit, correction[0]))
    # Joseph form: stays symmetric and positive with the inflated (Huber) innovation variance.
    i_kh = np.eye(3) - np.outer(gain, _H)
    r = s - float(_H @ ph)
    cov = i_kh @ p @ i_kh.T + r * np.outer(gain, gain)
    return AngleState.of(x + correction, cov), True


def step(
    state: CalibrationState, roll_deg: float, pitch_deg: float
) -> tuple[CalibrationState, CalibratedPose]:
    """Fold one frame's measured roll and pitch into the estimator.

    Args:
        state: the estimator before this frame (not changed).
        roll_deg, pitch_deg: the pose of the network's line for this frame (degrees).

    Returns:
        The new state and the frame's calibrated pose.

    Raises:
        CalibrationError: a measurement that is not finite.
    """
    if not (math.isfinite(roll_deg) and math.isfinite(pitch_deg)):
        raise CalibrationError(f"measured pose must be finite, got ({roll_deg}, {pitch_deg})")
    params = state.params
    robust = state.frames >= params.gate_after_frames
    angles: list[AngleState] = []
    accepted_all = True
    predicted = []
    for which, (angle, measured) in enumerate(((state.roll, roll_deg), (state.pitch, pitch_deg))):
        model = params.angle(which)
        prior = _predict(angle, model)
        predicted.append(prior)
        posterior, accepted = _update(prior, model, measured, params, robust, state.frames)
        angles.append(posterior)
        accepted_all = accepted_all and accepted
    if accepted_all:
        new = replace(state, roll=angles[0], pitch=angles[1], frames=state.frames + 1, gated_run=0)
    else:
        # A frame is one observation: rejected in either angle, it updates neither.
        new = replace(state, roll=predicted[0], pitch=predicted[1], gated_run=state.gated_run + 1)
        if new.gated_run >= params.reopen_after_frames:
            new = _reopen(new)
    return new, _pose(new, (roll_deg, pitch_deg), accepted_all)


def _reopen(state: CalibrationState) -> CalibrationState:
    def wide(angle: AngleState) -> AngleState:
        x, p = angle.arrays()
        p[0, :] = 0.0
        p[:, 0] = 0.0
        p[0, 0] = state.prior.sd_deg**2
        return AngleState.of(x, p)

    return replace(state, roll=wide(state.roll), pitch=wide(state.pitch), frames=0, gated_run=0)


def blend(mount_sd_deg: float, calibrated_sd_deg: float) -> float:
    """How much of the filter's estimate the calibrated pose takes (the rest is the measurement):
    1 once the mount's sd is below ``calibrated_sd_deg``, falling as ``(limit / sd)^2`` above."""
    if mount_sd_deg <= calibrated_sd_deg:
        return 1.0
    return (calibrated_sd_deg / mount_sd_deg) ** 2


def _pose(state: CalibrationState, measured: tuple[float, float], accepted: bool) -> CalibratedPose:
    limit = state.params.calibrated_sd_deg
    fused = []
    for angle, z in zip((state.roll, state.pitch), measured, strict=True):
        w = blend(angle.mount_sd, limit) if state.params.blend_until_calibrated else 1.0
        fused.append(w * (angle.mount + angle.road) + (1.0 - w) * z)
    return CalibratedPose(
        roll_deg=fused[0],
        pitch_deg=fused[1],
        mount_roll_deg=state.roll.mount,
        mount_pitch_deg=state.pitch.mount,
        mount_roll_sd_deg=state.roll.mount_sd,
        mount_pitch_sd_deg=state.pitch.mount_sd,
        frames=state.frames,
        status=state.status,
        accepted=accepted,
    )


# -- lines in, lines out ------------------------------------------------------------------------------
def measure(line: Horizon, intrinsics: Intrinsics) -> Pose:
    """The pose (roll, pitch) of a camera with these intrinsics that sees ``line``."""
    return pose_from_horizon(line, intrinsics)


def calibrated_line(
    pose: CalibratedPose, intrinsics: Intrinsics, width: float, height: float
) -> Horizon:
    """The calibrated pose's horizon in an image of this size (the inverse of :func:`measure`)."""
    return horizon_from_pose(Pose(pose.roll_deg, pose.pitch_deg), intrinsics, width, height)


def calibrate_sequence(
    lines: Sequence[Horizon],
    intrinsics: Sequence[Intrinsics] | Intrinsics,
    params: CalibrationParams | None = None,
    prior: MountPrior | None = None,
) -> tuple[list[Horizon], list[CalibratedPose]]:
    """Run a fresh estimator over one sequence's lines (the service's per-frame path, offline).

    Args:
        lines: the network's line per frame, each in its own image.
        intrinsics: per frame, or one for all frames, in the lines' pixels.
        params, prior: the estimator's constants and start (defaults: :class:`CalibrationParams`,
            a level mount of sd ``params.prior_sd_deg``).

    Returns:
        The calibrated line and pose of every frame.
    """
    per_frame = (
        [intrinsics] * len(lines) if isinstance(intrinsics, Intrinsics) else list(intrinsics)
    )
    if len(per_frame) != len(lines):
        raise CalibrationError(f"{len(per_frame)} intrinsics for {len(lines)} lines")
    state = CalibrationState.start(params, prior)
    out_lines: list[Horizon] = []
    poses: list[CalibratedPose] = []
    for line, k in zip(lines, per_frame, strict=True):
        measured = measure(line, k)
        state, pose = step(state, measured.roll_deg, measured.pitch_deg)
        poses.append(pose)
        out_lines.append(calibrated_line(pose, k, line.width, line.height))
    return out_lines, poses


def frames_to_settle(poses: Sequence[CalibratedPose], limit_deg: float = 0.5) -> int | None:
    """Frames until both mount sds are under ``limit_deg`` (1-based), None if they never are."""
    for index, pose in enumerate(poses):
        if pose.mount_roll_sd_deg < limit_deg and pose.mount_pitch_sd_deg < limit_deg:
            return index + 1
    return None
