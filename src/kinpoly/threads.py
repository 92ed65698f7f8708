"""numpy's BLAS on one thread while a per-frame loop runs.

The closed loop (``estimate``) and the controller's clip evaluation (``uhc.evaluate``) run one frame at a
time through small numpy products (the policies' numpy mirrors, ``kin.fast`` and ``uhc.fast``). numpy's
BLAS splits such products over every core the process may use, which costs more CPU time for products
this small (1.7x on 2 cores, docs/RESULTS.md) and, worse, changes their floating-point rounding with the core
count: the loop is chaotic, so the same command on a machine with another number of cores (or under
``taskset``) gave another draw of every result. :func:`one_blas_thread` holds BLAS at one thread inside
and gives the caller's setting back after; entering it costs ~10 us (one ``threadpoolctl`` controller,
made on first use, is reused).
"""

from __future__ import annotations

from contextlib import AbstractContextManager

__all__ = ["one_blas_thread"]

_CONTROLLER = None


def one_blas_thread() -> AbstractContextManager:
    """A context manager: numpy's BLAS (OpenBLAS, MKL, ...) limited to one thread inside."""
    global _CONTROLLER
    if _CONTROLLER is None:
        from threadpoolctl import ThreadpoolController

        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=1, user_api="blas")
