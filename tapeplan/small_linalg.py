"""Products of small matrices for the compiled per-step kernels.

numba's ``@`` calls BLAS even for 3×3 or 6×7 operands, about a microsecond each; at
the simulation's 8,000 steps a second these plain loops are several times cheaper.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def mm(A, B):
    """A B for small 2-D arrays (any memory layout)."""
    n, m, p = A.shape[0], A.shape[1], B.shape[1]
    out = np.zeros((n, p))
    for i in range(n):
        for k in range(m):
            a = A[i, k]
            for j in range(p):
                out[i, j] += a * B[k, j]
    return out


@njit(cache=True, inline="always")
def mv(A, x):
    """A x for a small 2-D array and a vector."""
    n, m = A.shape[0], A.shape[1]
    out = np.zeros(n)
    for i in range(n):
        acc = 0.0
        for k in range(m):
            acc += A[i, k] * x[k]
        out[i] = acc
    return out


@njit(cache=True, inline="always")
def dot(x, y):
    acc = 0.0
    for i in range(x.shape[0]):
        acc += x[i] * y[i]
    return acc
