"""Runs small dense linear algebra on one BLAS thread.

SPR's matrices are small (N ≤ a few thousand, D ≤ 3): multi-threaded OpenBLAS only spins on them and on a loaded
2-core machine made registrations several times slower, so every public registration entry point runs with one
BLAS thread (see ``docs/notes/registration.md``).
"""
import functools

from threadpoolctl import ThreadpoolController

__all__ = ["one_blas_thread"]

_BLAS_LIBS = ThreadpoolController().select(user_api="blas").lib_controllers



def one_blas_thread(fn):
    """Runs ``fn`` with one BLAS thread (switching only if some BLAS runs more); internal hot paths call
    ``fn.__wrapped__``."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        old = [lib.num_threads for lib in _BLAS_LIBS]
        if all(n == 1 for n in old):
            return fn(*args, **kwargs)
        for lib in _BLAS_LIBS:
            lib.set_num_threads(1)
        try:
            return fn(*args, **kwargs)
        finally:
            for lib, n in zip(_BLAS_LIBS, old):
                lib.set_num_threads(n)

    return wrapper
