"""numpy's BLAS held to one thread for a block of work, cheaply.

Work made of many small matrix products (a floor's scoring updates, one engine unit) runs
faster on one BLAS thread than on several (the threads' hand-offs cost more than the products;
measured: the demo campaign's simulation 9 s on one thread, 105 s on two), and gives the same
bits wherever it runs, since a multi-threaded BLAS sums in another order. The limit is lifted
when the block ends; the caller's own setting is restored.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator

_lock = threading.Lock()
_controller = None


def _get_controller():
    global _controller
    with _lock:
        if _controller is None:
            import scipy.linalg  # noqa: F401 - its BLAS is loaded before the libraries are listed
            from threadpoolctl import ThreadpoolController
            _controller = ThreadpoolController()
    return _controller


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block with every loaded BLAS on one thread (about 10 us to enter and leave)."""
    with _get_controller().limit(limits=1, user_api="blas"):
        yield
