"""The error ``horizon train`` raises for arguments or resumes it cannot honour."""

from __future__ import annotations


class TrainingError(RuntimeError):
    """Training cannot start or continue (bad arguments, a resume that does not match)."""
