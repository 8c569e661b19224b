"""Rendering results in memory: a JSON report and PNG figures as bytes, ready to be written."""

from __future__ import annotations

import io
import json
import math

__all__ = ["finite", "render_files", "version"]


def version() -> str:
    from bayesarm import __version__

    return __version__


def finite(value):
    """JSON has no inf/nan: map them to None (documented as "not available")."""
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def render_files(name: str, report: dict, figures: dict) -> dict[str, bytes]:
    """``{file name: bytes}``: the report as ``name`` (JSON) and every figure as PNG."""
    files = {name: (json.dumps(finite(report), indent=2, allow_nan=False) + "\n").encode()}
    for fname, fig in figures.items():
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=120)
        files[fname] = buf.getvalue()
    return files
