"""Checkpoints -> ONNX: one recurrent step with explicit state, parity, int8, Triton repository.

Public API::

    from model_export import export_step_onnx, check_parity, quantize_int8, write_triton_repository

    path = export_step_onnx(model, "models/default.onnx", metadata=build_metadata(model))
    report = check_parity(model, path, frames)          # frames (T, H, W, 3) uint8
    print(report.format()); assert report.passed

    # content-shaped: dynamic H and W (stride multiples), the rule in the metadata
    path = export_step_onnx(model, "runs/x/content.onnx", input_shape=InputShape("width", 448))
    reports = check_parity_shapes(model, path, {(448, 128): frames_448x128})

The graph's contract (names, dtypes, shapes, the ``horizon`` metadata) is
:mod:`horizon.model_metadata`; the verb is ``horizon export`` (:mod:`model_export.cli`).
Submodules import torch/onnxruntime, so this package imports them lazily.
"""

from __future__ import annotations

from typing import Any

_EXPORTS = {
    "export_step_onnx": "model_export.onnx_export",
    "build_metadata": "model_export.onnx_export",
    "read_metadata": "model_export.onnx_export",
    "read_input_shape": "model_export.onnx_export",
    "ExportError": "model_export.onnx_export",
    "check_parity": "model_export.parity",
    "check_parity_shapes": "model_export.parity",
    "ParityReport": "model_export.parity",
    "quantize_int8": "model_export.quantize",
    "compare_precision": "model_export.quantize",
    "write_triton_repository": "model_export.triton",
}


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'model_export' has no attribute {name!r}")


__all__ = sorted(_EXPORTS)
