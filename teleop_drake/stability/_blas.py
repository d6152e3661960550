"""Keep BLAS single-threaded around small dense eigenproblems.

The delay spectrum works on matrices of a few hundred rows; multi-threaded OpenBLAS is ~10x slower
on them on a loaded 2-core machine.  Uses threadpoolctl when installed, else the OpenBLAS builds
shipped inside numpy/scipy wheels through ctypes, else does nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os

_LIBS = None


def _openblas_libs():
    global _LIBS
    if _LIBS is not None:
        return _LIBS
    _LIBS = []
    try:
        import numpy
        import scipy
        dirs = [os.path.join(os.path.dirname(os.path.dirname(m.__file__)), f"{m.__name__}.libs") for m in (numpy, scipy)]
    except Exception:
        return _LIBS
    for d in dirs:
        for path in glob.glob(os.path.join(d, "*openblas*.so*")):
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            for set_name, get_name in (("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
                                       ("scipy_openblas_set_num_threads", "scipy_openblas_get_num_threads"),
                                       ("openblas_set_num_threads", "openblas_get_num_threads")):
                setter, getter = getattr(lib, set_name, None), getattr(lib, get_name, None)
                if setter is not None and getter is not None:
                    _LIBS.append((setter, getter))
                    break
    return _LIBS


@contextlib.contextmanager
def single_thread_blas():
    """Context manager: BLAS/LAPACK limited to one thread inside, restored afterwards."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        threadpool_limits = None
    if threadpool_limits is not None:
        with threadpool_limits(limits=1, user_api="blas"):
            yield
        return
    libs = _openblas_libs()
    saved = []
    for setter, getter in libs:
        try:
            saved.append((setter, int(getter())))
            setter(ctypes.c_int(1))
        except Exception:
            pass
    try:
        yield
    finally:
        for setter, n in saved:
            try:
                setter(ctypes.c_int(n))
            except Exception:
                pass
