"""The one compiler switch: physics kernels are plain numpy code compiled with numba.

The same source runs compiled everywhere (the fast integrator and the scipy reference
both call it), so there is one set of equations. Compiled code is cached on disk.

Kernels run without numba's reference-counted runtime (NRT): they allocate nothing (callers
pass every buffer), and so every array taken from a tuple or sliced costs nothing, where
the runtime's atomic reference counts cost ~15 ns each and were a third of an integrator
step. Floating-point errors follow numpy (x / 0 is inf or nan, no exception): the
integrators detect non-finite states. `kernel(inline=True)` marks a small helper that
is inlined into its callers before compilation; `kernel_by_type(stub)` registers, for the
Python function `stub`, an implementation chosen at compile time from the argument types
(the decorated function gets the numba types and returns the implementation).
"""

from numba import njit
from numba.extending import overload

_OPTIONS = dict(cache=True, nogil=True, error_model='numpy', _nrt=False, fastmath={'contract'})


def kernel(fn=None, *, inline: bool = False):
    """Compile a physics kernel (nopython, cached across runs); `@kernel` or
    `@kernel(inline=True)`."""
    opts = dict(_OPTIONS, inline='always') if inline else _OPTIONS
    if fn is None:
        return lambda f: njit(**opts)(f)
    return njit(**opts)(fn)


def kernel_by_type(stub):
    """Decorator: compile-time type dispatch for `stub` (inlined, same options as kernels)."""
    options = {k: v for k, v in _OPTIONS.items() if k != 'cache'}
    return overload(stub, inline='always', jit_options=options)
