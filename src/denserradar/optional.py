"""Optional accelerators, probed once (bottom layer: imports nothing of the project)."""

from __future__ import annotations

from functools import lru_cache


@lru_cache(maxsize=1)
def numba_available() -> bool:
    """True when numba imports (the JIT kernels of OS-CFAR and the neighbour search use it)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


__all__ = ["numba_available"]
