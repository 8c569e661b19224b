"""The one module that imports ArviZ: its daily "undergoing a major refactor" notice filtered."""

from __future__ import annotations

import warnings

with warnings.catch_warnings():
    # The notice begins with a newline; the filter's pattern must allow for it.
    warnings.filterwarnings("ignore", message=r"\s*ArviZ is undergoing", category=FutureWarning)
    import arviz as az
    from arviz.stats.ecdf_utils import ecdf_confidence_band

__all__ = ["az", "ecdf_confidence_band"]
