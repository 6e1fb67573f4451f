"""The one compiler switch: physics kernels are plain numpy code compiled with numba.

The same source runs compiled everywhere (the fast integrator and the scipy reference
both call it), so there is one set of equations. Compiled code is cached on disk.
"""

from numba import njit


def kernel(fn):
    """Compile a physics kernel (nopython, cached across runs)."""
    return njit(cache=True, nogil=True)(fn)
