#!/usr/bin/env bash
# Install a system OpenGL that MuJoCo's offscreen renderer can use (the rendered camera,
# tests/test_vision.py, tests/test_rendered_camera.py and notebook 05): Mesa's EGL
# (libegl1, libgl1-mesa-dri, libegl-mesa0) or, failing that, OSMesa (libosmesa6). Nothing is
# done when one of them is already there.
set -euo pipefail

have() { ldconfig -p 2>/dev/null | grep -q "$1"; }

if have "libEGL.so.1" && have "libEGL_mesa.so.0"; then
    echo "install-gl: Mesa's EGL is installed"
    exit 0
fi
if have "libOSMesa.so"; then
    echo "install-gl: OSMesa is installed"
    exit 0
fi

HERE="$(dirname "$0")"
bash "$HERE/apt-install.sh" libegl1 libgl1-mesa-dri libegl-mesa0 || bash "$HERE/apt-install.sh" libosmesa6
