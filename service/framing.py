"""From a sent frame to the model's input: decode at reduced scale, then one resample.

The geometry is :class:`horizon.geometry.ImageFit` of the *sent* image (its inverse maps the
model's line back exactly); this module only chooses how to produce the fitted pixels cheaply.

When the fit shrinks the frame by 2x or more (a 1242x375 KITTI frame goes into a 448x224 letterbox
at scale 0.361), the frame is first reduced by an integer factor ``k`` in 1, 2, 4, 8, the largest
that upsamples no axis (``k * max(scale_x, scale_y) <= 1``):

* a JPEG is decoded at ``1/k`` by libjpeg's DCT scaling (``cv2.IMREAD_REDUCED_COLOR_k``), which
  skips most of the inverse DCT; any other format is decoded whole and box-filtered by ``k``
  (``cv2.INTER_AREA`` at an integer factor, its fast path);
* either way the reduced image is ``ceil(W/k) x ceil(H/k)`` and its corner coordinates are exactly
  ``x / k`` of the sent image's (checked against a box filter in the tests). When ``W`` or ``H`` is
  not a multiple of ``k`` the last column or row also covers up to ``k - 1`` pixels beyond the edge,
  filled from the edge (libjpeg does this; the box filter is given the same replicated border).
  After the warp the canvas beyond the true content box is padding again, and the canvas row or
  column the content edge cuts is blended with the padding by the fraction the content covers.

Then one affine warp (:func:`horizon.imaging.apply_fit` with the fit of the reduced image, whose
remaining scale is above 1/2, so it never pre-shrinks) places the pixels. With ``reduce=False`` the
frame is decoded whole and fitted by :func:`horizon.imaging.apply_fit` as in training, pixel for
pixel (``HORIZON_DECODE_REDUCED=false``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from horizon import motion as travel
from horizon.edges import DETECT_WIDTH, Segments, find_segments
from horizon.geometry import ImageFit
from horizon.imaging import apply_fit
from service.images import ImageHeader, decode_bgr

UInt8Image = npt.NDArray[np.uint8]

REDUCTIONS = (8, 4, 2)


@dataclass(frozen=True)
class PreparedFrame:
    """A decoded frame fitted to the model input.

    Attributes:
        image: ``(input_height, input_width, 3)`` uint8 RGB, what the model sees.
        fit: how the *sent* image maps into ``image`` (see :class:`horizon.geometry.ImageFit`).
        width, height: size of the image that was sent, pixels.
        reduction: the integer factor the frame was reduced by before the resample (1: none).
        motion: the frame in grey at most :data:`horizon.motion.WIDTH` wide (what
            :func:`horizon.motion.epipole` tracks), when asked for; None otherwise.
        edge_grey: the grey frame its line segments are found in (:meth:`find_segments`, so a
            caller can find them while the model steps), decoded ``edge_reduction`` times smaller
            than the sent one, when edges were asked for; None otherwise.
    """

    image: UInt8Image
    fit: ImageFit
    width: int
    height: int
    reduction: int = 1
    motion: UInt8Image | None = None
    edge_grey: UInt8Image | None = None
    edge_reduction: int = 1

    def find_segments(self) -> Segments | None:
        """The sent image's line segments in its pixels (:mod:`horizon.edges`); None when the
        frame was prepared without edges."""
        if self.edge_grey is None:
            return None
        return segments_of(self.edge_grey, self.edge_reduction)

    @property
    def input_size(self) -> tuple[int, int]:
        """The model input ``(width, height)`` the frame was fitted to."""
        return int(self.image.shape[1]), int(self.image.shape[0])


def segments_of(image: UInt8Image, reduction: int = 1, bgr: bool = False) -> Segments:
    """Line segments of a decoded RGB (or ``bgr``) frame, in the pixels of the frame as sent when
    ``image`` was decoded ``reduction`` times smaller."""
    found = find_segments(image, bgr=bgr)
    if reduction == 1:
        return found
    # pixel centres: x_sent + 0.5 = (x_reduced + 0.5) * reduction
    return Segments((found.a + 0.5) * reduction - 0.5, (found.b + 0.5) * reduction - 0.5)


def edge_reduction(width: int, target: int = DETECT_WIDTH) -> int:
    """The largest ``k`` in 1, 2, 4, 8 that keeps a frame ``width`` wide at least 90 % of
    ``target`` wide (default :data:`horizon.edges.DETECT_WIDTH`), so its edges are found at about
    the detector's width (a 1242-pixel KITTI frame decodes at 621)."""
    for k in REDUCTIONS:
        if width // k >= 0.9 * target:
            return k
    return 1


def motion_of(image: UInt8Image, bgr: bool = False) -> UInt8Image:
    """A decoded RGB (or ``bgr``) frame in grey, at most :data:`horizon.motion.WIDTH` wide."""
    return travel.reduce(_grey(image, bgr))


def reduction_for(fit: ImageFit) -> int:
    """The largest ``k`` in 1, 2, 4, 8 with ``k * max(scale_x, scale_y) <= 1``."""
    largest = max(fit.scale_x, fit.scale_y)
    for k in REDUCTIONS:
        if k * largest <= 1.0:
            return k
    return 1


def reduced_size(width: int, height: int, k: int) -> tuple[int, int]:
    """Size of an image reduced by ``k`` (libjpeg's rounding: up)."""
    return math.ceil(width / k), math.ceil(height / k)


def fit_of_reduced(fit: ImageFit, k: int) -> ImageFit:
    """The same canvas, fitted from the sent image reduced by ``k`` (coordinates ``x / k``)."""
    width, height = reduced_size(int(fit.src_width), int(fit.src_height), k)
    return ImageFit(
        width,
        height,
        fit.dst_width,
        fit.dst_height,
        fit.scale_x * k,
        fit.scale_y * k,
        fit.pad_left,
        fit.pad_top,
    )


def box_reduce(image: UInt8Image, k: int) -> UInt8Image:
    """Average ``k x k`` blocks (edge-replicated to a multiple of ``k``), like a JPEG decoded at 1/k."""
    if k == 1:
        return image
    height, width = image.shape[:2]
    extra_x, extra_y = (-width) % k, (-height) % k
    if extra_x or extra_y:
        image = np.asarray(
            cv2.copyMakeBorder(image, 0, extra_y, 0, extra_x, cv2.BORDER_REPLICATE),
            dtype=np.uint8,
        )
    size = reduced_size(width, height, k)
    return np.asarray(cv2.resize(image, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)


def _clip_edge(canvas: UInt8Image, axis: int, edge: float, reach: float, pad_value: int) -> None:
    """Pad the canvas beyond ``edge`` along ``axis`` (0: rows, 1: columns), where the reduced
    image's replicated border (which ``reach``es that far) was warped in."""
    size = canvas.shape[axis]
    first = math.floor(edge)
    if first >= size or reach <= edge:
        return
    index: list[slice | int] = [slice(None), slice(None)]
    covered = edge - first
    if covered > 0:
        # The warp gave this row/column the replicated content over ``warped_share`` of it.
        warped_share = min(reach - first, 1.0)
        index[axis] = first
        row = canvas[tuple(index)].astype(np.float32)
        content = (row - (1.0 - warped_share) * pad_value) / warped_share
        blended = covered * content + (1.0 - covered) * pad_value
        canvas[tuple(index)] = np.clip(np.rint(blended), 0, 255).astype(np.uint8)
    index[axis] = slice(math.ceil(edge), None)
    canvas[tuple(index)] = pad_value


def warp_reduced(reduced: UInt8Image, fit: ImageFit, k: int, pad_value: int) -> UInt8Image:
    """Warp an image reduced by ``k`` (``ceil(W/k) x ceil(H/k)``) into the canvas of ``fit``."""
    canvas = np.array(apply_fit(reduced, fit_of_reduced(fit, k), pad_value=pad_value))
    _, _, right, bottom = fit.content_box
    width, height = reduced_size(int(fit.src_width), int(fit.src_height), k)
    _clip_edge(canvas, 0, bottom, fit.pad_top + fit.scale_y * k * height, pad_value)
    _clip_edge(canvas, 1, right, fit.pad_left + fit.scale_x * k * width, pad_value)
    return canvas


def fit_pixels(image: UInt8Image, fit: ImageFit, pad_value: int, reduce: bool = True) -> UInt8Image:
    """Fit a decoded full-size image (any channel order) into the canvas of ``fit``."""
    k = reduction_for(fit) if reduce else 1
    if k == 1:
        return apply_fit(image, fit, pad_value=pad_value)
    return warp_reduced(box_reduce(image, k), fit, k, pad_value)


def prepare_rgb(
    rgb: UInt8Image,
    fit: ImageFit,
    pad_value: int,
    reduce: bool = True,
    edges: bool = False,
    motion: bool = False,
) -> PreparedFrame:
    """Fit a decoded RGB ``(H, W, 3)`` frame to the model input (and keep its grey frame for
    its segments when ``edges``, for :mod:`horizon.motion` when ``motion``)."""
    height, width = rgb.shape[:2]
    k = reduction_for(fit) if reduce else 1
    fitted = fit_pixels(rgb, fit, pad_value, reduce)
    edge_grey = _grey(rgb, bgr=False) if edges else None
    grey = motion_of(rgb) if motion else None
    return PreparedFrame(np.ascontiguousarray(fitted), fit, width, height, k, grey, edge_grey)


def _grey(image: UInt8Image, bgr: bool) -> UInt8Image:
    code = cv2.COLOR_BGR2GRAY if bgr else cv2.COLOR_RGB2GRAY
    return np.asarray(cv2.cvtColor(image, code), dtype=np.uint8)


def prepare_encoded(
    data: bytes,
    header: ImageHeader,
    fit: ImageFit,
    pad_value: int,
    reduce: bool = True,
    edges: bool = False,
    motion: bool = False,
) -> PreparedFrame:
    """Decode (at reduced scale where it pays) and fit an encoded frame; ``fit`` is the sent size's.
    With ``edges``, also keep the grey frame its line segments are found in
    (:meth:`PreparedFrame.find_segments`), with ``motion`` its grey frame for
    :mod:`horizon.motion` (both from the image as decoded).

    Raises:
        BadImage: the bytes do not decode, or decode to another size than the header's.
    """
    k = reduction_for(fit) if reduce else 1
    if edges:  # the edges need the frame at least DETECT_WIDTH wide
        k = min(k, edge_reduction(header.width))
    if motion:  # and the tracks at least horizon.motion.WIDTH
        k = min(k, edge_reduction(header.width, travel.WIDTH))
    grey = edge_grey = None
    if k > 1 and header.format == "jpeg":
        decoded = decode_bgr(data, header, reduction=k)
        fitted = warp_reduced(decoded, fit, k, pad_value)
        decoded_at = k
    else:
        decoded = decode_bgr(data, header)
        fitted = fit_pixels(decoded, fit, pad_value, reduce)
        decoded_at = 1
    if edges:
        edge_grey = _grey(decoded, bgr=True)
    if motion:
        grey = motion_of(decoded, bgr=True)
    rgb = np.ascontiguousarray(cv2.cvtColor(fitted, cv2.COLOR_BGR2RGB), dtype=np.uint8)
    return PreparedFrame(rgb, fit, header.width, header.height, k, grey, edge_grey, decoded_at)
