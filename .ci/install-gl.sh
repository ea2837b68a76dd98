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

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null 2>&1; then
        SUDO="sudo"
    else
        echo "install-gl: not root and no sudo; install libegl1 libgl1-mesa-dri (or libosmesa6) by hand" >&2
        exit 1
    fi
fi

export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update
$SUDO apt-get install -y --no-install-recommends libegl1 libgl1-mesa-dri libegl-mesa0 \
    || $SUDO apt-get install -y --no-install-recommends libosmesa6
