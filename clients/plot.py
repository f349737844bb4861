"""The trajectory of a stream: offset and slope over time, raw, smoothed and calibrated (dashed,
when the stream had calibration on), with the truth if known.

Offset and slope are the normalised form of :mod:`horizon.geometry` (offset: the line's height at the
centre column minus half the image height, over the height, positive below the centre; slope in
degrees, positive rising to the right). With ground truth a panel shows ``L_e`` per frame; with lane
vanishing points (:mod:`clients.lanes`) a panel shows each point's height above or below the
lines. The offset panel states the label-free A_TV of the estimates
(:func:`clients.evaluation.estimate_a_tv`). Figures are small (100 dpi) so that committed PNGs stay in the tens of kilobytes.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes

from clients.evaluation import calibrated, estimate_a_tv
from clients.lanes import LanePoint
from clients.results import FrameResult
from horizon.data.labels import FrameLabel
from horizon.geometry import Horizon, max_horizon_error

DPI = 100
#: How each estimate is drawn: colour, line width, line style.
STYLES = {
    "raw": ("tab:orange", 0.8, "-"),
    "smoothed": ("tab:green", 2.0, "-"),
    "calibrated": ("tab:purple", 1.6, "--"),
}


def estimates(answered: Sequence[FrameResult]) -> dict[str, list[Horizon]]:
    """The lines of each estimate the results carry: raw, smoothed, and calibrated when every
    answered frame has one."""
    out = {"raw": [r.raw for r in answered], "smoothed": [r.smoothed for r in answered]}
    lines = [calibrated(r) for r in answered]
    if answered and all(line is not None for line in lines):
        out["calibrated"] = [line for line in lines if line is not None]
    return out


def plot_trajectory(
    results: Sequence[FrameResult],
    path: str | os.PathLike[str],
    labels: Sequence[FrameLabel] | None = None,
    fps: float | None = None,
    title: str = "",
    lane_points: Sequence[LanePoint] | None = None,
) -> Path:
    """Plot offset and slope over the stream (and ``L_e``, lane points when given).

    Args:
        results: the stream's results in frame order; frames without a horizon leave gaps.
        path: the PNG to write (its folder is created).
        labels: ground truth, paired with results by source frame index.
        fps: when given the x axis is in seconds, else in frames.
        title: the figure's title.
        lane_points: lane vanishing points of the streamed frames (same pixels as the results).
    """
    answered = [r for r in results if r.ok]
    scale = 1.0 / fps if fps else 1.0
    t = np.array([r.source_frame for r in answered], dtype=np.float64) * scale
    lines = estimates(answered)
    with_truth = bool(labels)
    panels = 2 + int(with_truth) + int(lane_points is not None)
    fig, axes = plt.subplots(panels, 1, figsize=(6.4, 1.4 + 1.3 * panels), sharex=True)
    for name, hs in lines.items():
        colour, width, style = STYLES[name]
        axes[0].plot(
            t, [h.offset for h in hs], color=colour, linewidth=width, linestyle=style, label=name
        )
        axes[1].plot(
            t, np.degrees([h.slope for h in hs]), color=colour, linewidth=width, linestyle=style
        )
    if labels:
        # The truth of the frames that were streamed (a run may stop early: --max-frames).
        shown = labels[: max((r.source_frame for r in results), default=-1) + 1]
        tt = np.arange(len(shown), dtype=np.float64) * scale
        truth = [label.horizon for label in shown]
        axes[0].plot(tt, [h.offset for h in truth], "k--", linewidth=1.2, label="truth")
        axes[1].plot(tt, np.degrees([h.slope for h in truth]), "k--", linewidth=1.2)
        paired = [(r, labels[r.source_frame]) for r in answered if r.source_frame < len(labels)]
        tp = np.array([r.source_frame for r, _ in paired], dtype=np.float64) * scale
        index = {id(r): i for i, r in enumerate(answered)}
        for name, hs in lines.items():
            colour, width, style = STYLES[name]
            errors = [
                max_horizon_error(hs[index[id(r)]].resize(lab.width, lab.height), lab.horizon)
                for r, lab in paired
            ]
            axes[2].plot(tp, errors, color=colour, linewidth=width, linestyle=style)
        axes[2].set_ylabel("$L_e$")
        axes[2].set_ylim(bottom=0)
    if lane_points is not None:
        _plot_lane_points(axes[-1], answered, lane_points, labels, scale)
    if len(answered) >= 2:
        a_tv = "A_TV of the estimate: " + ", ".join(
            f"{name} {estimate_a_tv(answered, name):.4f}" for name in lines
        )
        title = (title + "\n" if title else "") + a_tv
    axes[0].set_ylabel("offset (of height)")
    axes[0].invert_yaxis()  # lower on screen is lower on the plot
    axes[1].set_ylabel("slope (deg)")
    axes[-1].set_xlabel("time (s)" if fps else "frame")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=4, loc="upper right")
    if title:
        axes[0].set_title(title, fontsize=9)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=DPI)
    plt.close(fig)
    return out


def _plot_lane_points(
    ax: Axes,
    answered: Sequence[FrameResult],
    points: Sequence[LanePoint],
    labels: Sequence[FrameLabel] | None,
    scale: float,
) -> None:
    """Each lane point's height below (+) or above (-) the lines, as a fraction of the height."""
    by_frame = {r.source_frame: r for r in answered}
    for name, colour, width in (("raw", "tab:orange", 0.8), ("smoothed", "tab:green", 2)):
        tp, dist = [], []
        for p in points:
            if p.frame in by_frame:
                line = getattr(by_frame[p.frame], name)
                tp.append(p.frame * scale)
                dist.append((p.y - float(line.y_at(p.x))) / line.height)
        ax.plot(tp, dist, color=colour, linewidth=width)
        if name == "smoothed" and dist:
            summary = (
                f"median |point - smoothed| {np.median(np.abs(dist)):.4f} ({len(dist)} frames)"
            )
            ax.set_title(f"lane lines' vanishing point: {summary}", fontsize=8)
    if labels and answered:
        height = answered[0].raw.height  # the frames' (and so the points') height
        tt, dist = [], []
        for p in points:
            if p.frame < len(labels):
                truth = labels[p.frame].horizon
                truth = truth.resize(truth.width * height / truth.height, height)
                tt.append(p.frame * scale)
                dist.append((p.y - float(truth.y_at(p.x))) / height)
        ax.plot(tt, dist, "k--", linewidth=1.2)
    ax.axhline(0.0, color="grey", linewidth=0.6)
    ax.set_ylabel("lane point - line")
