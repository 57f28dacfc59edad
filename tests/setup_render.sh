#!/bin/sh
# Prints the MUJOCO_GL back end that renders offscreen on this machine (egl, else
# osmesa). Where neither works it installs Mesa's EGL and OSMesa from Debian's packages
# (as root; a fresh Debian or Ubuntu machine may lack them) and tries again.
# Usage: sh tests/setup_render.sh .venv/bin/python > .venv/.render
PY=${1:-python3}
works() {
    for gl in egl osmesa; do
        if MUJOCO_GL=$gl PYOPENGL_PLATFORM= "$PY" -c "
import mujoco
r = mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 8, 8)
r.render()
r.close()" >/dev/null 2>&1; then
            echo "$gl"
            return 0
        fi
    done
    return 1
}
works && exit 0
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "no offscreen OpenGL for MuJoCo: installing Mesa's EGL and OSMesa" >&2
    apt-get update -qq >&2 &&
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
            libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 >&2
    works && exit 0
fi
echo "error: no offscreen OpenGL for MuJoCo (tried MUJOCO_GL=egl and osmesa); install" \
    "libegl1 libegl-mesa0 libgl1-mesa-dri (EGL) or libosmesa6 (OSMesa)" >&2
exit 1
