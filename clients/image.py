"""``horizon image PATH``: one image through the service's REST endpoint; prints the JSON answer.

The image's bytes go as the raw request body (``Content-Type`` from the file's suffix) to
``POST /v1/horizon``, with ``fx, fy, cx, cy`` as query parameters when ``--intrinsics`` is given.
``--draw out.png`` writes the image with the horizon drawn on it.
"""

from __future__ import annotations

import argparse
import json
import mimetypes
import os
import sys
import time
from pathlib import Path
from typing import Any

import httpx

from clients.stream import parse_intrinsics


class ImageRequestError(RuntimeError):
    """The service refused the image or could not be reached."""


def request_horizon(
    path: str | os.PathLike[str],
    url: str = "http://127.0.0.1:8000",
    api_key: str | None = None,
    intrinsics: tuple[float, float, float, float] | None = None,
    timeout_s: float = 30.0,
    retries: int = 3,
) -> dict[str, Any]:
    """POST one image file to ``{url}/v1/horizon`` and return the decoded answer.

    A 503 (the service is busy: too many images in progress) is retried up to ``retries`` times,
    after the ``Retry-After`` seconds it asks for (at most 10 s each).

    Raises:
        ImageRequestError: on a connection failure or a non-2xx answer (the service's error code
            and message are in the exception's text).
        FileNotFoundError: when ``path`` does not exist.
    """
    image = Path(path)
    data = image.read_bytes()
    content_type = mimetypes.guess_type(image.name)[0] or "application/octet-stream"
    if not content_type.startswith("image/"):
        content_type = "image/jpeg"
    headers = {"Content-Type": content_type}
    if api_key:
        headers["Authorization"] = f"Bearer {api_key}"
    params = {}
    if intrinsics is not None:
        params = dict(zip(("fx", "fy", "cx", "cy"), (str(v) for v in intrinsics), strict=True))
    endpoint = url.rstrip("/") + "/v1/horizon"
    for attempt in range(retries + 1):
        try:
            response = httpx.post(
                endpoint, content=data, headers=headers, params=params, timeout=timeout_s
            )
        except httpx.HTTPError as exc:
            raise ImageRequestError(f"{endpoint}: {type(exc).__name__}: {exc}") from exc
        if response.status_code != 503 or attempt == retries:
            break
        time.sleep(_retry_after_s(response.headers.get("Retry-After")))
    if response.status_code >= 300:
        try:
            error = response.json().get("error", {})
            detail = f"{error.get('code')}: {error.get('message')}"
        except (ValueError, AttributeError):
            detail = response.text[:200]
        raise ImageRequestError(f"{endpoint}: HTTP {response.status_code}: {detail}")
    answer: dict[str, Any] = response.json()
    return answer


def _retry_after_s(value: str | None) -> float:
    try:
        return min(max(float(value or 1.0), 0.0), 10.0)
    except ValueError:
        return 1.0


def draw(path: str | os.PathLike[str], answer: dict[str, Any], out: str | os.PathLike[str]) -> Path:
    """Write ``path``'s image with the answer's horizon and pose drawn on it."""
    import cv2
    import numpy as np

    from clients.annotate import SMOOTHED_COLOUR, draw_line, draw_readout
    from clients.results import horizon_from_message

    decoded = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if decoded is None:
        raise ImageRequestError(f"{path}: OpenCV cannot read this image to draw on")
    image = np.asarray(decoded, dtype=np.uint8)
    horizon = horizon_from_message(answer["horizon"], answer["image_size"])
    draw_line(image, horizon, SMOOTHED_COLOUR, max(2, image.shape[0] // 120))
    pose = answer.get("pose") or {}
    if "roll_deg" in pose:
        draw_readout(
            image, [f"roll {pose['roll_deg']:+.2f} deg  pitch {pose['pitch_deg']:+.2f} deg"]
        )
    target = Path(out)
    target.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(target), image):
        raise ImageRequestError(f"{target}: cannot write (unknown suffix?)")
    return target


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="horizon image", description=__doc__)
    parser.add_argument("path", type=Path, help="image file (JPEG, PNG, WebP)")
    parser.add_argument("--url", default="http://127.0.0.1:8000", help="service base URL")
    parser.add_argument(
        "--draw", type=Path, metavar="PNG", help="write the image with the horizon drawn on it"
    )
    parser.add_argument(
        "--intrinsics", type=parse_intrinsics, metavar="FX,FY,CX,CY", help="intrinsics (pixels)"
    )
    parser.add_argument(
        "--api-key",
        metavar="KEY",
        default=os.environ.get("HORIZON_API_KEY"),
        help="API key (default: $HORIZON_API_KEY)",
    )
    args = parser.parse_args(argv)
    k = args.intrinsics
    try:
        answer = request_horizon(
            args.path,
            args.url,
            args.api_key,
            None if k is None else (k.fx, k.fy, k.cx, k.cy),
        )
        print(json.dumps(answer, indent=2))
        if args.draw is not None:
            print(f"wrote {draw(args.path, answer, args.draw)}", file=sys.stderr)
    except (ImageRequestError, OSError) as exc:
        print(f"horizon image: {exc}", file=sys.stderr)
        return 1
    return 0
