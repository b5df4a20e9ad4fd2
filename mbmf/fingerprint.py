"""The fingerprint of the numerics that decide a trial's last bits on this machine
(stamped on every trial by :func:`mbmf.loop.run_trial`; what it promises:
:mod:`mbmf.numerics`)."""

from __future__ import annotations

import functools
import platform

import numpy as np

__all__ = ["fingerprint", "same_numerics"]

_SIMD_FLAGS = ("avx512f", "avx512_bf16", "avx512_fp16", "avx2", "fma", "sse4_2")


def _cpu() -> str:
    """``"AuthenticAMD x86_64 avx2 fma sse4_2"``: the vendor and the SIMD extensions that
    numpy's and OpenBLAS's kernel dispatch look at (``/proc/cpuinfo``; the machine alone
    elsewhere)."""
    vendor, flags = "", set()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if key == "vendor_id" and not vendor:
                    vendor = value.strip()
                elif key == "flags":
                    flags = set(value.split())
                    break
    except OSError:
        pass
    simd = [f for f in _SIMD_FLAGS if f in flags]
    return " ".join([vendor or "unknown", platform.machine(), *simd])


@functools.cache
def fingerprint() -> dict[str, str]:
    """The numerics that decide a trial's last bits on this machine: numpy's version, the
    BLAS libraries loaded (implementation, version and the kernel chosen for this CPU, as
    threadpoolctl reports them), MuJoCo's version and the CPU class (:func:`_cpu`).

    Returns:
        ``{"numpy": ..., "blas": ..., "mujoco": ..., "cpu": ...}`` (strings).
    """
    import mujoco
    import scipy.linalg  # noqa: F401  (loads scipy's BLAS too)
    from threadpoolctl import threadpool_info

    np.ones((2, 2)) @ np.ones((2, 2))  # make sure numpy's BLAS is loaded
    blas = sorted(
        {
            f"{d.get('internal_api')} {d.get('version')} {d.get('architecture')}"
            for d in threadpool_info()
            if d.get("user_api") == "blas"
        }
    )
    return {
        "numpy": np.__version__,
        "blas": "; ".join(blas) or "unknown",
        "mujoco": mujoco.__version__,
        "cpu": _cpu(),
    }


def same_numerics(stored: dict | None) -> bool:
    """Whether a stored fingerprint (``None``: not recorded) is this machine's."""
    return stored is not None and dict(stored) == fingerprint()
