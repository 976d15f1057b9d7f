"""One BLAS thread per process, for every run: OpenBLAS splits even small products across
threads, which changes their round-off and, through an error-controlled integrator's step
sequence, a run's numbers (on the unfold Radau's evaluation count goes from 4149 with one thread
to 4176 with two; on ``a02`` Dormand-Prince's from 5857 to 5881). With one thread a run's numbers
are bit-identical through ``run``, ``reconfsim.run``, a sweep's worker or ``docs``, on any core
count."""

from __future__ import annotations

_PINNED = False


def single_thread_blas() -> None:
    """Limit numpy's and scipy's OpenBLAS (and OpenMP) to one thread in this process, once.

    threadpoolctl limits the libraries loaded when it is called, so numpy's and scipy's BLAS are
    loaded first (scipy's wheel brings its own OpenBLAS, loaded by ``scipy.linalg``).
    """
    global _PINNED
    if not _PINNED:
        import numpy  # noqa: F401
        import scipy.linalg  # noqa: F401
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
        _PINNED = True
