"""The squared-exponential kernel's exp, in numpy or in the package's compiled loops.

``Config.gp_kernels`` chooses (``GPDynamics(kernels=...)``):

* ``"numpy"`` (the default): ``np.exp``, and the squared distances of the sparse GPs' bound
  as ``|a|^2 + |b|^2 - 2 a.b`` (one GEMM). numpy's float64 exp is vectorised only on CPUs with
  AVX-512; elsewhere it is about a third of ``J_L`` (docs/performance.md).
* ``"native"``: :mod:`mbmf._native` (``mbmf/_native.c``, built with the package): a
  branch-free exp that the compiler vectorises, the same bits on every x86-64 CPU (within 2
  ulp of the exact value; ``tests/test_native.py``), the predictor's floor and flush of far
  rows fused into the same pass, and the bound's kernel matrices from the differences
  themselves. Results differ from ``"numpy"`` in round-off, so a trial's bits (and its store
  key) differ.
"""

from __future__ import annotations

import numpy as np

KERNELS = ("numpy", "native")
"""The values of ``Config.gp_kernels`` (:data:`mbmf.config.GP_KERNELS`, the same names: this
module imports nothing of the package, so that ``config.py`` may import it)."""

__all__ = ["KERNELS", "check_kernels", "exp_inplace", "native", "se_correlation", "sqdist"]

try:
    from mbmf import _native as native
except ImportError:  # the package was not built (a source tree used without installing)
    native = None


def require_native() -> None:
    """Raise a clear error where ``gp_kernels="native"`` is asked for and not built."""
    if native is None:
        raise RuntimeError(
            "gp_kernels='native' needs the compiled module mbmf._native, which is not built: "
            "reinstall the package with a C compiler present (pip install -e .; `make setup` "
            "does it), or use gp_kernels='numpy'"
        )


def check_kernels(kernels: str) -> None:
    """Raise ``ValueError`` for an unknown value, ``RuntimeError`` if ``"native"`` is not built."""
    if kernels not in KERNELS:
        raise ValueError(f"kernels must be one of {', '.join(KERNELS)}, got {kernels!r}")
    if kernels == "native":
        require_native()


def exp_inplace(K: np.ndarray, kernels: str, floor: float = -np.inf, tiny: float = 0.0) -> None:
    """``K = exp(max(K, floor))`` in place, values below ``tiny`` then set to zero.

    Args:
        K: C-contiguous float64 array of any shape.
        kernels: ``"numpy"`` or ``"native"`` (:data:`KERNELS`).
    """
    if kernels == "native":
        native.exp_inplace(K, floor, tiny)
        return
    if floor > -np.inf:
        np.maximum(K, floor, out=K)
    np.exp(K, out=K)
    if tiny > 0.0:
        K[K < tiny] = 0.0


def se_correlation(A: np.ndarray, B: np.ndarray, kernels: str) -> np.ndarray:
    """``exp(-|a_i - b_j|^2 / 2)`` for inputs already divided by the lengthscales.

    Args:
        A: ``(M, D)``; B: ``(N, D)``.

    Returns:
        ``(M, N)``. ``"numpy"``: from ``|a|^2 + |b|^2 - 2 a.b`` (one GEMM, clipped at 0);
        ``"native"``: from the differences.
    """
    if kernels == "native":
        out = np.empty((A.shape[0], B.shape[0]))
        native.se_kernel(np.ascontiguousarray(A, float), np.ascontiguousarray(B.T, float), out)
        return out
    return np.exp(-0.5 * sqdist(A, B))


def sqdist(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``(len(A), len(B))`` squared distances ``|a|^2 + |b|^2 - 2 a.b``, clipped at 0."""
    d = (A * A).sum(1)[:, None] + (B * B).sum(1)[None, :] - 2.0 * A @ B.T
    return np.maximum(d, 0.0)
