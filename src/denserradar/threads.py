"""Thread pools of the numerical libraries (bottom layer: imports nothing of the project).

numpy's BLAS (OpenBLAS in the wheels) starts one thread per core and, after each matrix product, lets
them spin-wait for the next one. Our numpy products are small (``N × 3`` rigid transforms, 64-channel
steering vectors), so the extra threads add no speed, only load: measured on the 2-core machine,
the dense-GT pipeline took 474 ms of CPU per frame at 4.1 frames/s with the default pool and 230 ms at
4.3 frames/s with one BLAS thread, and the spinning threads starved the simulator's parallel render
chunks and the batch runner's second worker process (benchmarks/gt.md, benchmarks/synth.md).
"""

from __future__ import annotations

import os

BLAS_ENV = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS")


def limit_blas_threads(threads: int = 1) -> bool:
    """Cap this process's BLAS thread pools at ``threads`` (via threadpoolctl), unless the user chose a
    size with ``OPENBLAS_NUM_THREADS``, ``MKL_NUM_THREADS`` or ``OMP_NUM_THREADS``.

    Returns True when the limit was applied. Process-wide and lasting: call it where the project owns
    the process (the CLI, batch workers, benchmarks), not from library functions.
    """
    if any(os.environ.get(name) for name in BLAS_ENV):
        return False
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # a dependency, but degrade to the default pool rather than fail
        return False
    threadpool_limits(limits=int(threads), user_api="blas")
    return True


__all__ = ["BLAS_ENV", "limit_blas_threads"]
