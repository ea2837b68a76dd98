#!/usr/bin/env bash
# Install the system GL libraries MuJoCo's offscreen renderer needs (the rendered camera,
# tests/test_vision.py and the rendered-camera runs): Mesa's EGL (libegl1, libgl1-mesa-dri)
# and, as the fallback, OSMesa (libosmesa6). Nothing is done when they are already there.
set -euo pipefail

have() { ldconfig -p 2>/dev/null | grep -q "$1"; }

missing=()
have "libEGL.so.1" || missing+=(libegl1)
have "libGLX_mesa.so.0\|libEGL_mesa.so.0" || missing+=(libgl1-mesa-dri libegl-mesa0)
have "libOSMesa.so" || missing+=(libosmesa6)

if [ ${#missing[@]} -eq 0 ]; then
    echo "install-gl: EGL and OSMesa already installed"
    exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null 2>&1; then
        SUDO="sudo"
    else
        echo "install-gl: not root and no sudo; install the Debian packages ${missing[*]} by hand" >&2
        exit 1
    fi
fi

export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update
$SUDO apt-get install -y --no-install-recommends "${missing[@]}"
