"""The one compiler switch: physics kernels are plain numpy code compiled with numba.

The same source runs compiled everywhere (the fast integrator and the scipy reference
both call it), so there is one set of equations. Compiled code is cached on disk. numba
re-validates a cached kernel against its own file only, yet the code of every kernel it
calls, from any file, is compiled into it; so at import the caches of every kernel module
whose own or imported kernel sources changed since they were written are dropped
(`drop_stale_caches`), and the next run recompiles them.

Kernels run without numba's reference-counted runtime (NRT): they allocate nothing (callers
pass every buffer), and so every array taken from a tuple or sliced costs nothing, where
the runtime's atomic reference counts cost ~15 ns each and were a third of an integrator
step. Floating-point errors follow numpy (x / 0 is inf or nan, no exception): the
integrators detect non-finite states. Arithmetic may be fused (a * b + c), reassociated
and divide by reciprocals, which moves results only at round-off (measured: the rhs 8 %
faster); nan and inf keep their meaning. `kernel(inline=True)` marks a small helper that
is inlined into its callers before compilation; `kernel_by_type(stub)` registers, for the
Python function `stub`, an implementation chosen at compile time from the argument types
(the decorated function gets the numba types and returns the implementation).
"""

from hashlib import sha256
from pathlib import Path
import re

from numba import njit
from numba.extending import overload

_OPTIONS = dict(cache=True, nogil=True, error_model='numpy', _nrt=False,
                fastmath={'contract', 'reassoc', 'nsz', 'arcp'})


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


def drop_stale_caches(root: Path = Path(__file__).parent) -> list[str]:
    """Delete the numba caches of every kernel module whose source, or the source of a
    kernel module it imports (directly or not, this file included), changed since its
    caches were made; returns those modules' names. Modules of numba intrinsics count as
    kernel modules: their code is compiled into the kernels that call them."""
    package = root.name
    kernels = {p: p.read_text(encoding='utf-8') for p in sorted(root.rglob('*.py'))}
    kernels = {p: t for p, t in kernels.items()
               if p.name == 'jit.py' or '@kernel' in t or '@intrinsic' in t}
    by_name = {'.'.join((package,) + p.relative_to(root).with_suffix('').parts): p
               for p in kernels}

    def closure(p, seen):
        seen.add(p)
        for name, q in by_name.items():
            if q not in seen and re.search(rf'\b(from|import) {re.escape(name)}\b', kernels[p]):
                closure(q, seen)
        return seen

    dropped = []
    for p in kernels:
        digest = sha256(b''.join(q.read_bytes() for q in sorted(closure(p, set())))).hexdigest()
        marker = p.parent / '__pycache__' / f'{p.stem}.kernels.sha256'
        if marker.is_file() and marker.read_text() == digest:
            continue
        try:
            for f in (p.parent / '__pycache__').glob(f'{p.stem}.*.nb[ic]'):
                f.unlink(missing_ok=True)
            marker.parent.mkdir(exist_ok=True)
            marker.write_text(digest)
        except OSError:      # a read-only install: its sources do not change either
            continue
        dropped.append(p.stem)
    return dropped


drop_stale_caches()
