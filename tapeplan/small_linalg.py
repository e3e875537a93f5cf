"""Products of small matrices for the compiled per-step kernels.

numba's ``@`` calls BLAS even for 3×3 or 6×7 operands, about a microsecond each; at
the simulation's 8,000 steps a second these plain loops are several times cheaper.
``fdot`` forms its sum as BLAS does (fused multiply-adds, in order), so it replaces an
``@`` without changing a bit of the results; ``mm`` and ``mv`` (plain products and sums)
stand where plain loops always were.  The ``_into`` forms write into given arrays: a numba
allocation costs ~30 ns, and the simulation's step would make dozens of them.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic


@njit(cache=True, inline="always")
def mm_into(A, B, out):
    """out = A B for small 2-D arrays (any memory layout; ``out`` must not alias A or B)."""
    n, m, p = A.shape[0], A.shape[1], B.shape[1]
    out[:, :] = 0.0
    for i in range(n):
        for k in range(m):
            a = A[i, k]
            for j in range(p):
                out[i, j] += a * B[k, j]
    return out


@njit(cache=True, inline="always")
def mm(A, B):
    """A B for small 2-D arrays (any memory layout)."""
    return mm_into(A, B, np.empty((A.shape[0], B.shape[1])))


@njit(cache=True, inline="always")
def mv_into(A, x, out):
    """out = A x for a small 2-D array and a vector (``out`` must not alias x)."""
    n, m = A.shape[0], A.shape[1]
    for i in range(n):
        acc = 0.0
        for k in range(m):
            acc += A[i, k] * x[k]
        out[i] = acc
    return out


@njit(cache=True, inline="always")
def mv(A, x):
    """A x for a small 2-D array and a vector."""
    return mv_into(A, x, np.empty(A.shape[0]))


@njit(cache=True, inline="always")
def dot(x, y):
    acc = 0.0
    for i in range(x.shape[0]):
        acc += x[i] * y[i]
    return acc


@intrinsic
def fma(typingctx, a, b, c):
    """a b + c rounded once (LLVM's llvm.fma.f64; a single instruction on x86-64 since 2013)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        f = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(f, [context.cast(builder, a, t, types.float64) for a, t in zip(args, signature.args)])

    return sig, codegen


@njit(cache=True, inline="always")
def fdot(x, y):
    """x·y as BLAS's ddot forms it, fused multiply-adds in order: the value of numba's ``x @ y``
    to the last bit, without the BLAS call (~50 ns for a 3-vector; this takes ~2 ns)."""
    acc = x[0] * y[0]
    for i in range(1, x.shape[0]):
        acc = fma(x[i], y[i], acc)
    return acc


@njit(cache=True, inline="always")
def cross_into(a, b, out):
    """out = a × b (3-vectors), the arithmetic of np.cross (which costs ~180 ns in numba)."""
    a0, a1, a2, b0, b1, b2 = a[0], a[1], a[2], b[0], b[1], b[2]
    out[0] = a1 * b2 - a2 * b1
    out[1] = a2 * b0 - a0 * b2
    out[2] = a0 * b1 - a1 * b0
    return out


@njit(cache=True, inline="always")
def cross(a, b):
    """a × b (3-vectors) into a new array, as np.cross."""
    return cross_into(a, b, np.empty(3))


@njit(cache=True)
def cholesky_into(A, n, L, min_pivot):
    """Factor the leading n×n block of a symmetric A (its lower triangle is read) as L Lᵀ,
    into L (only its lower triangle is written); False, stopping there, at a pivot not above
    ``min_pivot`` (the block is not positive definite enough)."""
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > min_pivot:
            return False
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            acc = A[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
    return True


@njit(cache=True)
def cholesky_substitute_into(L, n, B, X):
    """X (n×m, must not alias B) with L Lᵀ X = B, by the two triangular solves; returns X."""
    for c in range(B.shape[1]):
        for i in range(n):  # L y = b
            acc = B[i, c]
            for k in range(i):
                acc -= L[i, k] * X[k, c]
            X[i, c] = acc / L[i, i]
        for i in range(n - 1, -1, -1):  # Lᵀ x = y
            acc = X[i, c]
            for k in range(i + 1, n):
                acc -= L[k, i] * X[k, c]
            X[i, c] = acc / L[i, i]
    return X


@njit(cache=True)
def cholesky_solve_into(A, B, L, X):
    """X with A X = B for a small symmetric positive definite A (n×n; its lower triangle is
    read) and B (n×m), by Cholesky A = L Lᵀ, with the factor L (n×n) and X (n×m, must not
    alias B) in given arrays; returns X.  np.linalg.solve and inv go through LAPACK, ~1–2 µs
    a call for 6×6 or 7×7; this takes a few hundred ns."""
    n = A.shape[0]
    if not cholesky_into(A, n, L, 0.0):
        raise np.linalg.LinAlgError("Matrix is not positive definite.")
    return cholesky_substitute_into(L, n, B, X)
