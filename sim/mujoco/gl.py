"""Headless OpenGL backend selection: EGL by default, OSMesa as the fallback.

MuJoCo and PyOpenGL fix their backend when first imported, from ``MUJOCO_GL``
and ``PYOPENGL_PLATFORM``, so :func:`configure_backend` runs when ``sim.mujoco``
is imported, before anything imports ``mujoco``. A value the user set is kept.
"""

from __future__ import annotations

import ctypes.util
import os
import sys

BACKENDS: tuple[str, ...] = ("egl", "osmesa")
"""Headless backends, in order of preference."""

SYSTEM_PACKAGES: dict[str, str] = {
    "egl": "libegl1 and libgl1-mesa-dri (Debian/Ubuntu; mesa-libEGL and mesa-dri-drivers on Fedora)",
    "osmesa": "libosmesa6 (Debian/Ubuntu; mesa-libOSMesa on Fedora)",
}
"""The system packages that provide each backend."""

_LIBRARIES = {"egl": "EGL", "osmesa": "OSMesa"}


class RenderBackendError(RuntimeError):
    """No headless OpenGL backend could be used."""


def library_available(backend: str) -> bool:
    """Whether the shared library of ``backend`` can be found on this system."""
    return ctypes.util.find_library(_LIBRARIES[backend]) is not None


def configure_backend() -> str | None:
    """Choose the backend and export it for MuJoCo and PyOpenGL.

    Never raises, so scene authoring works without any OpenGL; the renderer
    raises :class:`RenderBackendError` when it finds no backend.

    Returns:
        The backend in use (``MUJOCO_GL``'s value), or None if neither EGL nor
        OSMesa is installed.

    """
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if not chosen:
        available = [b for b in BACKENDS if library_available(b)]
        if not available:
            return None
        chosen = available[0]
        if "mujoco" not in sys.modules:
            os.environ["MUJOCO_GL"] = chosen
    if chosen in BACKENDS:
        os.environ.setdefault("PYOPENGL_PLATFORM", chosen)
    return chosen


def missing_backend_message(detail: str = "") -> str:
    """The error text for a missing or broken headless backend."""
    lines = [
        "MuJoCo cannot render off-screen: no working headless OpenGL backend.",
        f"  EGL (default): install {SYSTEM_PACKAGES['egl']}.",
        f"  OSMesa (fallback, set MUJOCO_GL=osmesa): install {SYSTEM_PACKAGES['osmesa']}.",
        "Run `python scripts/doctor.py` to see which backend works.",
    ]
    if detail:
        lines.insert(1, f"  cause: {detail}")
    return "\n".join(lines)


def gl_context_class(backend: str | None) -> type:
    """The MuJoCo GL context class of ``backend`` (``"egl"`` or ``"osmesa"``).

    Raises:
        RenderBackendError: If there is no backend or it cannot be imported.

    """
    if backend is None:
        raise RenderBackendError(missing_backend_message())
    try:
        if backend == "egl":
            from mujoco.egl import GLContext
        elif backend == "osmesa":
            from mujoco.osmesa import GLContext
        else:
            from mujoco.rendering.classic.gl_context import GLContext
    except Exception as exc:  # ImportError, OSError or PyOpenGL errors for a missing library
        raise RenderBackendError(missing_backend_message(f"{backend}: {exc}")) from None
    return GLContext
