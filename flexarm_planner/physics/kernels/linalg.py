"""Small dense linear algebra the kernels share, written out (no BLAS, no allocation): the
in-place Cholesky solve, Gaussian elimination, the matrix product and the matrix exponential."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def cholesky_solve(M, x):
    """Solve M z = x in place (z into x) for a symmetric positive definite M (n, n) by the
    in-place Cholesky factorisation M = L L^T (the lower triangle of M, the only part read, is
    overwritten with L).  Returns False when a pivot is not positive (M is not positive
    definite, and x is not a solution)."""
    n = x.shape[0]
    ok = True
    for j in range(n):
        s = M[j, j]
        for p in range(j):
            s -= M[j, p] * M[j, p]
        if not s > 0.0:
            ok = False
        M[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            s = M[i, j]
            for p in range(j):
                s -= M[i, p] * M[j, p]
            M[i, j] = s / M[j, j]
    for i in range(n):
        s = x[i]
        for p in range(i):
            s -= M[i, p] * x[p]
        x[i] = s / M[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for p in range(i + 1, n):
            s -= M[p, i] * x[p]
        x[i] = s / M[i, i]
    return ok


@njit(cache=True, nogil=True)
def matmul(X, Y, out):
    """out = X Y for X (a, b), Y (b, c); out must not be X or Y."""
    for i in range(X.shape[0]):
        for j in range(Y.shape[1]):
            s = 0.0
            for q in range(X.shape[1]):
                s += X[i, q] * Y[q, j]
            out[i, j] = s


@njit(cache=True, nogil=True)
def expm(X, out, T1):
    """out = exp(X) for X (m, m): scaling and squaring, Taylor of degree 8 on X / 2^s with
    ||X / 2^s||_1 <= 1/2 (truncation below 6e-9 relative, far below the frozen-matrix step's
    own error); T1 (m, m) is scratch."""
    m = X.shape[0]
    norm = 0.0
    for j in range(m):
        c = 0.0
        for i in range(m):
            c += abs(X[i, j])
        norm = max(norm, c)
    sq = 0
    while norm > 0.5 and sq < 60:
        norm *= 0.5
        sq += 1
    scale = 0.5 ** sq
    # Horner: exp(Y) ~ I + Y (I + Y/2 (I + Y/3 (... (I + Y/8))))
    for i in range(m):
        for j in range(m):
            out[i, j] = (1.0 if i == j else 0.0)
    for d in range(8, 0, -1):
        matmul(X, out, T1)
        f = scale / d
        for i in range(m):
            for j in range(m):
                out[i, j] = (1.0 if i == j else 0.0) + f * T1[i, j]
    for _ in range(sq):
        matmul(out, out, T1)
        for i in range(m):
            for j in range(m):
                out[i, j] = T1[i, j]


@njit(cache=True, nogil=True)
def solve_general(A, X):
    """X (n, c) := A^-1 X for a general A (n, n) (overwritten) by Gaussian elimination with
    partial pivoting; returns False for a singular A."""
    n, c = X.shape[0], X.shape[1]
    for j in range(n):
        piv = j
        for i in range(j + 1, n):
            if abs(A[i, j]) > abs(A[piv, j]):
                piv = i
        if not abs(A[piv, j]) > 0.0:
            return False
        if piv != j:
            for q in range(n):
                A[j, q], A[piv, q] = A[piv, q], A[j, q]
            for q in range(c):
                X[j, q], X[piv, q] = X[piv, q], X[j, q]
        for i in range(j + 1, n):
            f = A[i, j] / A[j, j]
            for q in range(j, n):
                A[i, q] -= f * A[j, q]
            for q in range(c):
                X[i, q] -= f * X[j, q]
    for j in range(n - 1, -1, -1):
        for q in range(c):
            s = X[j, q]
            for p in range(j + 1, n):
                s -= A[j, p] * X[p, q]
            X[j, q] = s / A[j, j]
    return True
