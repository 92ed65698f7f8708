"""numpy's BLAS is held at one thread while the per-frame loops run (kinpoly.threads)."""

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from kinpoly.threads import one_blas_thread


def _blas_threads() -> list[int]:
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


def test_one_blas_thread_limits_inside_and_restores_after():
    np.ones((4, 4)) @ np.ones((4, 4))  # numpy's BLAS is loaded
    assert _blas_threads(), "numpy has a BLAS that threadpoolctl sees"
    with threadpool_limits(2, user_api="blas"):  # the caller's own setting, kept around the loop
        before = _blas_threads()
        with one_blas_thread():
            assert set(_blas_threads()) == {1}
        assert _blas_threads() == before
