"""``--method tcstereo``: adapter from the network predictor to the run pipeline's StereoMethod.

Stub (signatures first).
"""

from __future__ import annotations

from typing import Any

__all__ = ["create", "has_default_weights", "describe_default_weights"]


def has_default_weights() -> bool:
    """True when shipped weights exist in ``tcstereo_cli/weights/``."""
    raise NotImplementedError


def describe_default_weights() -> dict[str, Any] | None:
    """Description of the shipped weights (path, preset, sha256) or None when absent."""
    raise NotImplementedError


def create(**options: Any) -> Any:
    """Build the TC-Stereo StereoMethod from CLI options (weights, preset, iters,
    single_frame, precision, device)."""
    raise NotImplementedError
