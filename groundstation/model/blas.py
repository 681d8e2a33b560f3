"""One BLAS thread for the small dense linear algebra of the planners (pure).

The eigensolves of a game are small (hundreds of nodes) and run one after another: a
second BLAS thread gains nothing there, and with the cores shared it spins after each
call while the next step runs. Measured on 2 shared cores: a dense 200-node ``eigh``
took 24 ms with two threads against 8 ms with one, and a game's first-order responses
ran about half as fast after a two-thread ``eigh`` as after a one-thread one.
"""

from __future__ import annotations

import functools
from contextlib import AbstractContextManager

from threadpoolctl import ThreadpoolController

__all__ = ["one_blas_thread"]


@functools.cache
def _controller() -> ThreadpoolController:
    """The process's BLAS libraries (found once)."""
    return ThreadpoolController()


def one_blas_thread() -> AbstractContextManager:
    """A context in which BLAS runs on the calling thread alone.

    Returns
    -------
    contextlib.AbstractContextManager
        Restores the previous thread counts on exit.
    """
    return _controller().limit(limits=1, user_api="blas")
