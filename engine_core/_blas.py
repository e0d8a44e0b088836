"""One BLAS thread for the pipelines' numerics: their matrices are small.

Identification, tuning and the loop checks make thousands of BLAS / LAPACK calls on
matrices of a few to a few dozen rows (a 4x4 ``expm`` per trial of a transfer-function
fit).  A multithreaded OpenBLAS wakes its thread pool for each of them; on a machine whose
cores are busy the hand-off dominates: a 4x4 ``scipy.linalg.expm`` took 6.0 ms with the
default threads against 0.03 ms with one (2 cores, load 9, `bench/bench_paper.py`'s machine).
:func:`single_blas_thread` limits BLAS to one thread for the duration of a call (through
threadpoolctl, which works after numpy has loaded its BLAS) and restores it afterwards.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import ParamSpec, TypeVar

from threadpoolctl import threadpool_limits

P = ParamSpec("P")
R = TypeVar("R")


def single_blas_thread(func: Callable[P, R]) -> Callable[P, R]:
    """Run ``func`` with BLAS limited to one thread (module docstring)."""

    @functools.wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        with threadpool_limits(limits=1, user_api="blas"):
            return func(*args, **kwargs)

    return wrapper
