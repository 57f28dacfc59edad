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
