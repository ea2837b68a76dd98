"""The OpenGL backend MuJoCo renders with: chosen once, before the first renderer starts.

MuJoCo's Python bindings pick their GL context class from the environment variable
``MUJOCO_GL`` when ``mujoco`` is first imported, and PyOpenGL fixes its platform
(``PYOPENGL_PLATFORM``) when it is first imported. A headless machine needs ``egl`` (Mesa's
or a GPU's EGL) or ``osmesa`` (Mesa's software renderer); the default, GLFW, needs a display.

``configure_gl`` honours ``MUJOCO_GL`` when it is set. Otherwise it tries ``egl``, then
``osmesa``, each in a fresh interpreter (a backend that fails to load leaves PyOpenGL bound
to its platform, so the trial cannot happen in this process), and sets ``MUJOCO_GL`` to the
first that renders. If ``mujoco`` was imported earlier with another backend and PyOpenGL is
not loaded yet, MuJoCo's context module is re-read so that the choice takes effect.
``check_gl`` then starts a context in this process and turns any failure into one
``RenderingError`` line that says what was tried and what to install.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys

from ..exceptions import PbvsError

__all__ = [
    "BACKENDS",
    "DEBIAN_PACKAGES",
    "RenderingError",
    "check_gl",
    "configure_gl",
    "import_mujoco",
    "rendering_error",
]

#: The headless backends tried, in order, when ``MUJOCO_GL`` is not set.
BACKENDS = ("egl", "osmesa")
#: What to install on Debian/Ubuntu for each backend.
DEBIAN_PACKAGES = {"egl": "libegl1 libgl1-mesa-dri", "osmesa": "libosmesa6"}
#: How long a trial of one backend may take [s] (a Mesa software context starts in < 2 s).
PROBE_TIMEOUT = 60.0

# A renderer on an empty model, drawn once: the least that proves a backend works.
_PROBE = (
    "import mujoco\n"
    "model = mujoco.MjModel.from_xml_string('<mujoco/>')\n"
    "renderer = mujoco.Renderer(model, 8, 8)\n"
    "renderer.update_scene(mujoco.MjData(model))\n"
    "renderer.render()\n"
    "renderer.close()\n"
)
_GL_CONTEXT_MODULE = "mujoco.rendering.classic.gl_context"


class RenderingError(PbvsError, RuntimeError):
    """No OpenGL context could be started for offscreen rendering."""


class _State:
    backend: str | None = None  # the configured backend; None: none works
    configured = False
    attempts: list[str] = []  # "backend: why it failed", for the error message
    checked = False


def _probe(backend: str) -> str | None:
    """Why ``backend`` cannot render in a fresh interpreter (None: it can)."""
    env = dict(os.environ, MUJOCO_GL=backend)
    env.pop("PYOPENGL_PLATFORM", None)
    try:
        run = subprocess.run(
            [sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=PROBE_TIMEOUT
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"{type(exc).__name__}: {exc}"
    if run.returncode == 0:
        return None
    lines = [line.strip() for line in run.stderr.splitlines() if line.strip()]
    return lines[-1] if lines else f"exit status {run.returncode}"


def _rebind_mujoco(backend: str) -> None:
    """Make an already imported ``mujoco`` use ``backend`` (its GL context class is read at import)."""
    module = sys.modules.get(_GL_CONTEXT_MODULE)
    if module is None or getattr(module, "_MUJOCO_GL", backend) == backend:
        return
    platform = os.environ.get("PYOPENGL_PLATFORM", "")
    if "OpenGL" in sys.modules and platform.lower() != backend:
        # PyOpenGL is bound to another platform for the life of this process.
        _State.attempts.append(
            f"{backend}: mujoco and PyOpenGL were imported with MUJOCO_GL={module._MUJOCO_GL!r} "
            f"(PYOPENGL_PLATFORM={platform!r}) before configure_gl()"
        )
        _State.backend = None
        return
    importlib.reload(module)


def configure_gl() -> str | None:
    """Choose the backend (``MUJOCO_GL`` if set, else the first of ``BACKENDS`` that renders).

    Sets ``os.environ["MUJOCO_GL"]``; call it before the first renderer (``CameraRenderer``
    does). Returns the backend, or None if none works (``check_gl`` says why). The choice is
    made once per process.
    """
    if _State.configured:
        return _State.backend
    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    if requested:
        _State.backend = requested
    else:
        for backend in BACKENDS:
            why = _probe(backend)
            if why is None:
                _State.backend = backend
                break
            _State.attempts.append(f"{backend}: {why}")
    if _State.backend is not None:
        os.environ["MUJOCO_GL"] = _State.backend
        _rebind_mujoco(_State.backend)
    _State.configured = True
    return _State.backend


def rendering_error(detail: str) -> RenderingError:
    """The one-line ``RenderingError``: ``MUJOCO_GL``, ``detail`` (what failed and why), what to install."""
    packages = " or ".join(f"{DEBIAN_PACKAGES[b]} ({b})" for b in BACKENDS)
    requested = os.environ.get("MUJOCO_GL", "")
    return RenderingError(
        f"no OpenGL renderer could start (MUJOCO_GL={requested!r}; {detail}); on Debian/Ubuntu "
        f"install {packages} and set MUJOCO_GL to egl or osmesa"
    )


def import_mujoco():
    """``import mujoco``, with its refusal of an unknown ``MUJOCO_GL`` value (a RuntimeError
    at import, before any renderer) raised as ``RenderingError``."""
    try:
        import mujoco
    except RuntimeError as exc:
        if "MUJOCO_GL" not in str(exc):
            raise
        raise rendering_error(f"import mujoco: {exc}") from exc
    return mujoco


def _render_once() -> None:
    """In this process, what ``_PROBE`` does in a fresh one: a renderer on an empty model, drawn once."""
    mujoco = import_mujoco()
    model = mujoco.MjModel.from_xml_string("<mujoco/>")
    renderer = mujoco.Renderer(model, 8, 8)
    try:
        renderer.update_scene(mujoco.MjData(model))
        renderer.render()
    finally:
        renderer.close()


def check_gl() -> str:
    """Start a GL context in this process; return the backend or raise ``RenderingError``.

    The message is one line: the value of ``MUJOCO_GL``, each backend tried and why it failed,
    and the Debian packages that provide EGL (``libegl1 libgl1-mesa-dri``) and OSMesa
    (``libosmesa6``).
    """
    backend = configure_gl()
    if backend is None:
        raise rendering_error("tried " + "; ".join(_State.attempts))
    if _State.checked:
        return backend
    try:
        _render_once()
    except Exception as exc:  # any failure of a third-party backend means: cannot render
        message = " ".join(str(exc).split())
        raise rendering_error(f"{backend}: {type(exc).__name__}: {message}") from exc
    _State.checked = True
    return backend
