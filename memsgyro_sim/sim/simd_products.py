"""Small matrix-vector products on SIMD registers, for the Lawson step and the gyro loop.

numba switches LLVM's SLP vectorizer off (numba PR #8852), and its loop vectorizer never
sees loops of 3 to 12 iterations: LLVM unrolls them first. So the Lawson step's 6 x 6 and
6 x 3 products, its 12-long stage sums and the Brownian increment G z compiled to scalar
code only. `column_products`, a numba intrinsic, emits them directly as LLVM vector
operations: a 4-lane multiply-add per 4 output entries (then 2 lanes, then 1), which AVX2
executes as one fused instruction. It is LLVM's `fmuladd`, fused where the CPU has FMA and
a multiply and an add where it has not (a strict `fma` would become a libm call per lane
there), as the kernels' `contract` flag allows; LLVM splits the lanes to what the CPU has
(aarch64: two 2-lane NEON instructions), so the result is the same anywhere up to the
order and fusion of the additions. Measured on the EPYC host: one
`integrator.lawson_step` 1027 -> 940 ns (docs/performance.md, "SIMD products").

No library does this for numba's compiled code; it is written here as IR (llvmlite, which
numba compiles with) in the smallest general form the two callers need."""

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

_F64 = ir.DoubleType()
_I64 = ir.IntType(64)
_I32 = ir.IntType(32)
LANES = (4, 2, 1)             # vector widths used, widest first


def _vector(width: int):
    return ir.VectorType(_F64, width) if width > 1 else _F64


def lane_chunks(n: int) -> list[tuple[int, int]]:
    """(start, width) pieces covering 0..n-1 with the widest vectors first (6 -> 4 + 2)."""
    out, start = [], 0
    for width in LANES:
        while n - start >= width:
            out.append((start, width))
            start += width
    return out


def _fma(builder, a, b, c, width):
    """a b + c, fused where the CPU can (llvm.fmuladd)."""
    t = _vector(width)
    name = f'llvm.fmuladd.v{width}f64' if width > 1 else 'llvm.fmuladd.f64'
    fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(t, [t, t, t]), name)
    return builder.call(fn, [a, b, c])


def _broadcast(builder, x, width):
    if width == 1:
        return x
    t = _vector(width)
    v = builder.insert_element(ir.Constant(t, ir.Undefined), x, ir.Constant(_I32, 0))
    return builder.shuffle_vector(v, ir.Constant(t, ir.Undefined),
                                  ir.Constant(ir.VectorType(_I32, width), [0] * width))


def _at(builder, data, index, offset, width):
    """Pointer to `width` doubles at data[index + offset] (index an LLVM value)."""
    p = builder.gep(data, [builder.add(index, ir.Constant(_I64, offset))])
    return builder.bitcast(p, _vector(width).as_pointer()) if width > 1 else p


def _is_c_float_array(t) -> bool:
    """An aligned C-contiguous float64 array (loads and stores assume 8-byte alignment)."""
    return (isinstance(t, types.Array) and t.dtype == types.float64 and t.layout == 'C'
            and t.aligned)


@intrinsic
def column_products(typingctx, M, m0, K, R, x, x0, alpha, out, o0, add):
    """out[o0 + r] = (out[o0 + r] if add else 0) + alpha sum_k M.flat[m0 + R k + r] x[x0 + k]
    for r < R, k < K: a product with the matrix stored by columns of length R.

    M, x, out: aligned C-contiguous float64 arrays, out writable (it may be M's own array
    outside the columns read); alpha any real number; R and add compile-time constants; K
    a constant (the product unrolled) or a run-time count (a loop). The sums stay in
    registers and out is written once, after every read. No bounds checks, like the
    kernels that call it.
    """
    constant = isinstance(R, types.IntegerLiteral) and isinstance(add, types.BooleanLiteral)
    if not (constant and isinstance(K, types.Integer)
            and all(_is_c_float_array(t) for t in (M, x, out)) and out.mutable
            and all(isinstance(t, types.Integer) for t in (m0, x0, o0))
            and isinstance(alpha, (types.Integer, types.Float))):
        return None
    n_r, accumulate = R.literal_value, add.literal_value
    n_k = K.literal_value if isinstance(K, types.IntegerLiteral) else None
    sig = types.void(M, m0, K, R, x, x0, alpha, out, o0, add)

    def codegen(context, builder, signature, args):
        def data(i):
            return cgutils.create_struct_proxy(signature.args[i])(
                context, builder, value=args[i]).data

        def index(i):
            return context.cast(builder, args[i], signature.args[i], types.int64)

        m, xs, ys = data(0), data(4), data(7)
        m_at, x_at, o_at = index(1), index(5), index(8)
        a = context.cast(builder, args[6], signature.args[6], types.float64)
        chunks = lane_chunks(n_r)
        dst = [_at(builder, ys, o_at, r, w) for r, w in chunks]
        sums = [builder.load(d, align=8) if accumulate else ir.Constant(_vector(w), None)
                for d, (r, w) in zip(dst, chunks)]

        def add_column(k, sums):
            """sums + alpha x[x0 + k] M[:, k] (k an LLVM int64)."""
            xk = builder.fmul(a, builder.load(_at(builder, xs, builder.add(x_at, k), 0, 1)))
            at = builder.add(m_at, builder.mul(k, ir.Constant(_I64, n_r)))
            return [_fma(builder, builder.load(_at(builder, m, at, r, w), align=8),
                         _broadcast(builder, xk, w), acc, w)
                    for acc, (r, w) in zip(sums, chunks)]

        if n_k is not None:
            for k in range(n_k):
                sums = add_column(ir.Constant(_I64, k), sums)
        else:
            # Accumulators in stack slots that LLVM promotes to registers (mem2reg).
            slots = [cgutils.alloca_once_value(builder, v) for v in sums]
            with cgutils.for_range(builder, index(2)) as loop:
                new = add_column(loop.index, [builder.load(sl) for sl in slots])
                for sl, v in zip(slots, new):
                    builder.store(v, sl)
            sums = [builder.load(sl) for sl in slots]
        for d, v in zip(dst, sums):
            builder.store(v, d, align=8)
        return context.get_dummy_value()

    return sig, codegen
