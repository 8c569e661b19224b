"""The persistent XLA compilation cache: what makes a second run of the same shapes start fast.

A cold ``bayesarm calibrate`` of the bundled tracker dataset takes ~28 s on two cores, mostly
tracing and compiling the point model's exact Hessian; with the cache filled by a first run, a
new process takes ~9 s (measured 2026-12-13).
"""

from __future__ import annotations

import jax

__all__ = ["enable_compilation_cache"]


def enable_compilation_cache() -> None:
    """Reuse XLA compilations across processes and runs (NUTS compiles for ~8 s on two cores, a
    point model's Hessian ~20 s): every CLI command and the validation suite's Dask workers call
    this. The folder is
    $BAYESARM_CACHE_DIR, else ~/.cache/bayesarm/jax; BAYESARM_CACHE_DIR="" switches it off."""
    import os
    from pathlib import Path

    folder = os.environ.get("BAYESARM_CACHE_DIR")
    if folder is None:
        base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
        folder = str(base / "bayesarm" / "jax")
    if folder:
        jax.config.update("jax_compilation_cache_dir", folder)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
