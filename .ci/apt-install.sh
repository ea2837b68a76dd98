#!/usr/bin/env bash
# Install Debian packages (the arguments) with apt-get, as root or through sudo: the one place
# the CI scripts (install-browser.sh, install-gl.sh) install system packages.
set -euo pipefail

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null 2>&1; then
        SUDO="sudo"
    else
        echo "apt-install: not root and no sudo; install the Debian packages $* by hand" >&2
        exit 1
    fi
fi

export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update
$SUDO apt-get install -y --no-install-recommends "$@"
