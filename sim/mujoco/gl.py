"""Headless OpenGL backend selection: EGL by default, OSMesa as the fallback.

MuJoCo and PyOpenGL fix their backend when first imported, from ``MUJOCO_GL``
and ``PYOPENGL_PLATFORM``, so :func:`configure_backend` runs when ``sim.mujoco``
is imported, before anything imports ``mujoco``. A value the user set is kept;
if it names a backend whose library is not installed, MuJoCo is imported with
its OpenGL disabled (scene authoring still works) and the renderer raises
:class:`RenderBackendError` with :func:`missing_backend_message`.

A process that has created an OpenGL context cannot create one in a ``fork``-ed
child: EGL (and Mesa's rasterizer threads) inherit a state that never recovers,
and the child hangs forever in context creation. :func:`note_context_created`
records the context and :func:`check_fork_safety` turns the hang into an error
that names the fix (worker start method ``"spawn"`` or ``"forkserver"``). A context
inherited by such a child hangs as well when it is used: the renderer checks
:func:`check_context_owner` on every call.
"""

from __future__ import annotations

import contextlib
import ctypes.util
import importlib
import os
import sys
from collections.abc import Callable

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


class ForkedContextError(RuntimeError):
    """An OpenGL context was requested in a fork of a process that already had one."""


_context_pid: int | None = None
"""Id of the process that created an OpenGL context here (None: none was created)."""
_forked_after_context = False
"""True in a ``fork``-ed child of a process that had created an OpenGL context."""


def note_context_created() -> None:
    """Record that this process created an OpenGL context (called by the renderer)."""
    global _context_pid
    _context_pid = os.getpid()


def _after_fork_in_child() -> None:
    global _forked_after_context, _context_pid
    if _context_pid is not None:
        _forked_after_context = True
        _context_pid = None


os.register_at_fork(after_in_child=_after_fork_in_child)


def forked_after_context() -> bool:
    """Whether this process is a ``fork``-ed child of a process that had an OpenGL context."""
    return _forked_after_context


def fork_message() -> str:
    """The error text for a renderer created in a fork of a rendering process."""
    return (
        f"cannot create an OpenGL context in process {os.getpid()}: it was forked from a process that "
        "had already created one, and the context creation would hang forever. Start worker processes "
        'with start_method "spawn" or "forkserver" (e.g. SubprocVecEnv(..., start_method="spawn"), '
        'multiprocessing.get_context("spawn")), or create no renderer in the parent before forking.'
    )


def inherited_context_message(owner: int) -> str:
    """The error text for a renderer used in a process other than the one that created it."""
    return (
        f"this renderer's OpenGL context belongs to process {owner}, not to process {os.getpid()}: it was "
        "inherited through a fork, and using it here would hang forever. Create the environment in the "
        'process that uses it, and start worker processes with start_method "spawn" or "forkserver" '
        '(e.g. multiprocessing.get_context("spawn")).'
    )


def check_context_owner(owner: int | None) -> None:
    """Raise instead of hanging when a context created in process ``owner`` is used in another one.

    Raises:
        ForkedContextError: In a ``fork``-ed child that inherited the context.

    """
    if owner is not None and owner != os.getpid():
        raise ForkedContextError(inherited_context_message(owner))


def check_fork_safety() -> None:
    """Raise instead of hanging when an OpenGL context is about to be created in such a fork.

    Raises:
        ForkedContextError: In a ``fork``-ed child of a process that created a context.

    """
    if _forked_after_context:
        raise ForkedContextError(fork_message())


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
        if not library_available(chosen) and "mujoco" not in sys.modules:
            _import_mujoco_without_gl()
    return chosen


def _import_mujoco_without_gl() -> None:
    """Import MuJoCo with its OpenGL disabled, then restore the user's ``MUJOCO_GL``.

    MuJoCo imports the backend named by ``MUJOCO_GL`` when it is first imported, and
    PyOpenGL fails with an AttributeError when that backend's library is missing.
    """
    saved = os.environ["MUJOCO_GL"]
    os.environ["MUJOCO_GL"] = "disable"
    try:
        with contextlib.suppress(Exception):  # a broken MuJoCo install fails later, with its own error
            importlib.import_module("mujoco")
    finally:
        os.environ["MUJOCO_GL"] = saved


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
    if backend in BACKENDS and not library_available(backend):
        raise RenderBackendError(
            missing_backend_message(f"MUJOCO_GL={backend}, but the {_LIBRARIES[backend]} library is not installed")
        )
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


def _never() -> bool:
    return False


def current_check(context: object) -> Callable[[], bool]:
    """A test of whether MuJoCo GL ``context`` is the calling thread's current one.

    Making a context current costs far more under EGL than asking which one is
    (PyOpenGL's checked ``eglMakeCurrent``), and a renderer that renders every
    step is almost always current already. Under EGL the test asks the driver,
    so a context another renderer made current in between is always noticed;
    other backends answer False (their context is made current every time).
    """
    handle = getattr(context, "_context", None)
    if handle is None or type(context).__module__ != "mujoco.egl":
        return _never
    address = handle.address
    raw = _raw_egl_get_current_context()
    if raw is not None:
        # The driver's own entry point, without PyOpenGL's wrapper and error check (every render asks).
        return lambda: raw() == address
    from mujoco.egl import egl_ext

    def is_current() -> bool:
        current = egl_ext.eglGetCurrentContext()
        return bool(current) and current.address == address

    return is_current


def _raw_egl_get_current_context() -> Callable[[], int | None] | None:
    """``eglGetCurrentContext`` of the EGL library PyOpenGL loaded, as a bare ctypes function (None: unavailable).

    It returns the current context's address, or None where there is none.
    """
    try:
        from OpenGL import platform

        return ctypes.CFUNCTYPE(ctypes.c_void_p)(("eglGetCurrentContext", platform.PLATFORM.EGL))
    except Exception:  # another platform, or a PyOpenGL without the EGL library: the wrapped call serves
        return None
