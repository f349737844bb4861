"""``POST /v1/horizon``: one image in, its horizon and pose out (the model from a zero state)."""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncGenerator
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from starlette.datastructures import UploadFile
from starlette.formparsers import MultiPartException, MultiPartParser

from horizon.geometry import GeometryError, Intrinsics
from service.auth import key_is_valid, request_key
from service.context import ServiceContext
from service.errors import ApiError
from service.images import BadImage, ImageTooLarge, UnsupportedImage, check_limits
from service.protocol import ErrorResponse, HorizonModel, HorizonResponse, pose_model
from service.routes import Context
from service.stream import StreamState

router = APIRouter(tags=["horizon"])

_MULTIPART_OVERHEAD = 64 * 1024
_OPENAPI_BODY: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "description": "The encoded image (JPEG, PNG, WebP, BMP) as the raw body with an "
        "`image/*` content type, or as the multipart field `file`.",
        "content": {
            "image/*": {"schema": {"type": "string", "format": "binary"}},
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "properties": {"file": {"type": "string", "format": "binary"}},
                    "required": ["file"],
                }
            },
        },
    }
}

FocalLength = Annotated[float | None, Query(gt=0.0, allow_inf_nan=False, description="pixels")]
PrincipalPoint = Annotated[float | None, Query(allow_inf_nan=False, description="pixels")]


async def _read_body(request: Request, limit: int) -> bytes:
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise ApiError(413, "too_large", f"body is {declared} bytes; the limit is {limit}")
    chunks: list[bytes] = []
    total = 0
    async for chunk in request.stream():
        total += len(chunk)
        if total > limit:
            raise ApiError(413, "too_large", f"body exceeds the limit of {limit} bytes")
        chunks.append(chunk)
    return b"".join(chunks)


async def _image_bytes(request: Request, limit: int) -> bytes:
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type.startswith("image/"):
        return await _read_body(request, limit)
    if content_type == "multipart/form-data":
        body = await _read_body(request, limit + _MULTIPART_OVERHEAD)

        async def once() -> AsyncGenerator[bytes, None]:
            yield body

        parser = MultiPartParser(
            request.headers, once(), max_files=1, max_fields=16, max_part_size=_MULTIPART_OVERHEAD
        )
        try:
            form = await parser.parse()
        except MultiPartException as exc:
            raise ApiError(400, "bad_request", f"malformed multipart body: {exc.message}") from exc
        upload = form.get("file")
        if not isinstance(upload, UploadFile):
            raise ApiError(422, "invalid_request", "multipart body needs a file field named 'file'")
        data = await upload.read()
        await upload.close()
        if len(data) > limit:
            raise ApiError(413, "too_large", f"image is {len(data)} bytes; the limit is {limit}")
        return data
    raise ApiError(
        415,
        "unsupported_media_type",
        f"Content-Type {content_type or 'missing'}: send the image raw as image/* "
        "or as the multipart field 'file'",
    )


def _intrinsics(
    fx: float | None, fy: float | None, cx: float | None, cy: float | None
) -> Intrinsics | None:
    given = [v is not None for v in (fx, fy, cx, cy)]
    if not any(given):
        return None
    if not all(given) or fx is None or fy is None or cx is None or cy is None:
        raise ApiError(422, "invalid_request", "give all of fx, fy, cx, cy or none of them")
    try:
        return Intrinsics(fx, fy, cx, cy)
    except GeometryError as exc:
        raise ApiError(422, "invalid_request", str(exc)) from exc


@router.post(
    "/v1/horizon",
    response_model=HorizonResponse,
    response_model_exclude_none=True,  # input_size only for a content-shaped model
    summary="Horizon and pose of one image",
    responses={
        status: {"model": ErrorResponse, "description": text}
        for status, text in (
            (400, "the image cannot be decoded"),
            (401, "missing or wrong API key"),
            (413, "image too large (bytes or pixels)"),
            (415, "not an image content type or format"),
            (422, "invalid query parameters or form"),
            (503, "too many images in progress (Retry-After) or shutting down"),
        )
    },
    openapi_extra=_OPENAPI_BODY,
)
async def estimate_horizon(
    request: Request,
    context: Context,
    fx: FocalLength = None,
    fy: FocalLength = None,
    cx: PrincipalPoint = None,
    cy: PrincipalPoint = None,
) -> HorizonResponse:
    """Pose uses the given intrinsics, or the default (60 degrees horizontal FOV, centred)."""
    started = time.perf_counter()
    settings = context.settings
    if not key_is_valid(
        request_key(request.headers, request.query_params, False), settings.api_keys
    ):
        context.metrics.errors.labels(code="unauthorized").inc()
        raise ApiError(401, "unauthorized", "missing or wrong API key (Authorization: Bearer KEY)")
    if context.draining:
        raise ApiError(503, "overloaded", "the server is shutting down")
    intrinsics = _intrinsics(fx, fy, cx, cy)
    if context.rest_in_flight >= settings.max_rest_in_flight:
        context.metrics.errors.labels(code="overloaded").inc()
        raise ApiError(
            503,
            "overloaded",
            f"{context.rest_in_flight} images are in progress (HORIZON_MAX_REST_IN_FLIGHT); "
            "retry shortly",
            headers={"Retry-After": "1"},
        )
    context.rest_in_flight += 1
    try:
        return await _estimate(request, context, intrinsics, started)
    finally:
        context.rest_in_flight -= 1


async def _estimate(
    request: Request, context: ServiceContext, intrinsics: Intrinsics | None, started: float
) -> HorizonResponse:
    settings = context.settings
    data = await _image_bytes(request, settings.max_message_bytes)
    try:
        header = check_limits(data, settings.max_message_bytes, settings.max_pixels)
    except ImageTooLarge as exc:
        context.metrics.errors.labels(code="too_large").inc()
        raise ApiError(413, "too_large", str(exc)) from exc
    except UnsupportedImage as exc:
        context.metrics.errors.labels(code="bad_image").inc()
        raise ApiError(415, "unsupported_media_type", str(exc)) from exc
    except BadImage as exc:
        context.metrics.errors.labels(code="bad_image").inc()
        raise ApiError(400, "bad_image", str(exc)) from exc
    engine = context.engine
    loop = asyncio.get_running_loop()
    try:
        prepared = await loop.run_in_executor(
            context.decode_pool,
            lambda: engine.prepare_encoded(data, header, settings.decode_reduced),
        )
    except BadImage as exc:
        context.metrics.errors.labels(code="bad_image").inc()
        raise ApiError(400, "bad_image", str(exc)) from exc
    # A content-shaped model runs each image at its own shape (a fresh stream with no shape).
    stream = StreamState.for_engine(engine, "rest", "", smoothing=1.0, intrinsics=intrinsics)
    result = await context.scheduler.step(prepared.image, stream.state_for(prepared.input_size))
    try:
        estimate = stream.observe(0, prepared.fit, result)
    except GeometryError as exc:
        raise ApiError(500, "model_error", f"the model's output is unusable: {exc}") from exc
    latency_s = time.perf_counter() - started
    context.metrics.frames.labels(transport="rest").inc()
    context.metrics.latency.labels(transport="rest").observe(latency_s)
    return HorizonResponse(
        image_size=(estimate.width, estimate.height),
        input_size=estimate.input_size,
        horizon=HorizonModel.of(estimate.raw),
        pose=pose_model(estimate),
        latency_ms=latency_s * 1000.0,
    )
