"""Choose MuJoCo's off-screen OpenGL back end before MuJoCo is imported.

MuJoCo reads ``MUJOCO_GL`` when it is first imported. The package default is ``egl``
(hardware or Mesa EGL, no display needed); if no EGL library is present, ``osmesa``
(software rendering, Debian package ``libosmesa6``) is used instead. A value that the user
has set is always respected.
"""

from __future__ import annotations

import ctypes.util
import os

__all__ = ["configure_gl"]


def configure_gl() -> str:
    """Set ``MUJOCO_GL`` / ``PYOPENGL_PLATFORM`` if unset and return the back end in use."""
    backend = os.environ.get("MUJOCO_GL")
    if not backend:
        backend = "egl" if ctypes.util.find_library("EGL") else "osmesa"
        os.environ["MUJOCO_GL"] = backend
    if backend in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    return backend
