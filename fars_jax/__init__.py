"""fars_jax: fuzzy-logic adaptive reward shaping for PPO drone racing in JAX + MJX."""

import ctypes.util as _ctypes_util
import os as _os
import sys as _sys

__version__ = "0.1.0"

# MuJoCo picks its OpenGL back end when it is first imported, and its default (GLFW)
# needs a display. Videos (fars_jax.render) render offscreen: without a display, and
# unless the user chose one, take EGL (NVIDIA or Mesa) or else OSMesa, where found.
if (
    _sys.platform.startswith("linux")
    and "MUJOCO_GL" not in _os.environ
    and not _os.environ.get("DISPLAY")
    and "mujoco" not in _sys.modules
):
    for _gl, _lib in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if _ctypes_util.find_library(_lib):
            _os.environ["MUJOCO_GL"] = _gl
            break

# mujoco.mjx imports its optional Warp back end on first import and print()s "Failed
# to import warp" twice when it is absent. That is harmless (MJX's JAX back end is the
# one used), so what this one import prints is swallowed, before brax or the env
# import MJX.
if "mujoco.mjx" not in _sys.modules:
    import contextlib as _contextlib
    import io as _io

    # (a MuJoCo without MJX: nothing to silence)
    with _contextlib.redirect_stdout(_io.StringIO()), _contextlib.suppress(ImportError):
        import mujoco.mjx.warp  # noqa: F401
