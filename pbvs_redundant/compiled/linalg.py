"""Small dense linear algebra for the compiled code: products as plain loops, Cholesky.

From Python every numpy call costs microseconds whatever its size; compiled, the products of
the step's small matrices are cheaper as loops, and larger ones go to BLAS.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import jit, jit_inline

__all__ = ["cho_solve", "cholesky", "finite_matrix", "finite_vector", "mm", "mmt", "mtm", "mtv", "mv", "spd_inverse"]

#: Products larger than this many multiply-adds go to BLAS; smaller ones are plain loops.
BLAS_WORK = 1000


@jit
def mm(A, B):
    """A @ B."""
    a, b = A.shape
    c = B.shape[1]
    if a * b * c > BLAS_WORK:
        return np.ascontiguousarray(A) @ np.ascontiguousarray(B)
    out = np.zeros((a, c))
    for i in range(a):
        for k in range(b):
            x = A[i, k]
            for j in range(c):
                out[i, j] += x * B[k, j]
    return out


@jit
def mmt(A, B):
    """A @ B.T."""
    a, b = A.shape
    c = B.shape[0]
    if a * b * c > BLAS_WORK:
        return np.ascontiguousarray(A) @ np.ascontiguousarray(B.T)
    out = np.empty((a, c))
    for i in range(a):
        for j in range(c):
            acc = 0.0
            for k in range(b):
                acc += A[i, k] * B[j, k]
            out[i, j] = acc
    return out


@jit
def mtm(A, B):
    """A.T @ B."""
    a, b = A.shape
    c = B.shape[1]
    out = np.zeros((b, c))
    for k in range(a):
        for i in range(b):
            x = A[k, i]
            for j in range(c):
                out[i, j] += x * B[k, j]
    return out


@jit
def mv(A, x):
    """A @ x."""
    a, b = A.shape
    out = np.empty(a)
    for i in range(a):
        acc = 0.0
        for k in range(b):
            acc += A[i, k] * x[k]
        out[i] = acc
    return out


@jit
def mtv(A, x):
    """A.T @ x."""
    a, b = A.shape
    out = np.zeros(b)
    for k in range(a):
        xk = x[k]
        for j in range(b):
            out[j] += A[k, j] * xk
    return out


@jit
def cholesky(A):
    """Lower L with L L^T = A, or an empty array when A is not positive definite."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return np.empty((0, 0))
        d = math.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    return L


@jit
def cho_solve(L, B):
    """A^-1 B (n, c) from the Cholesky factor L of A (row sweeps, contiguous inner loops)."""
    n, c = B.shape
    X = np.ascontiguousarray(B).copy()
    for i in range(n):  # L Y = B
        for k in range(i):
            lik = L[i, k]
            for j in range(c):
                X[i, j] -= lik * X[k, j]
        inv = 1.0 / L[i, i]
        for j in range(c):
            X[i, j] *= inv
    for i in range(n - 1, -1, -1):  # L^T X = Y
        for k in range(i + 1, n):
            lki = L[k, i]
            for j in range(c):
                X[i, j] -= lki * X[k, j]
        inv = 1.0 / L[i, i]
        for j in range(c):
            X[i, j] *= inv
    return X


@jit
def spd_inverse(M):
    """M^-1 (full) of a symmetric positive definite M read from its upper triangle, or an
    empty array when M is not positive definite."""
    n = M.shape[0]
    A = np.empty((n, n))
    for i in range(n):
        for j in range(i, n):
            A[i, j] = M[i, j]
            A[j, i] = M[i, j]
    L = cholesky(A)
    if L.shape[0] == 0:
        return L
    return cho_solve(L, np.eye(n))


@jit_inline
def symmetric(M):
    """The symmetric matrix whose upper triangle M holds (Pinocchio fills only that of M^-1)."""
    n = M.shape[0]
    S = np.empty((n, n))
    for i in range(n):
        for j in range(i, n):
            S[i, j] = M[i, j]
            S[j, i] = M[i, j]
    return S


@jit
def finite_vector(x):
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return False
    return True


@jit
def finite_matrix(A):
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            if not np.isfinite(A[i, j]):
                return False
    return True
