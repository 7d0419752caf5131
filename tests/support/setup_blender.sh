#!/bin/sh
# Sets up the virtualenv with Blender as a Python module (bpy from PyPI) for
# the Blender interop test (tests/integration/blender.rs), run by
# `make blender`, which `make test` depends on. Idempotent: a virtualenv that
# runs and carries the stamp of its pin is left alone.
#
#   setup_blender.sh VENV
#
# bpy 5.2 wheels need CPython 3.13, bpy 5.0 is the newest for 3.11. The
# interpreter is found like `make setup` finds its own (by name on PATH),
# and also in pyenv's versions folder, since a pyenv shim for a version that
# is not selected is on PATH but does not run; BLENDER_PYTHON overrides.
set -eu

VENV=${1:-.venv-blender}
PIN_313="bpy==5.2.3"
PIN_311="bpy==5.0.1"

# Echoes the first interpreter of version $1 (e.g. 3.13) that runs.
find_python() {
    version=$1
    pyenv_root=$(pyenv root 2>/dev/null || echo "${PYENV_ROOT:-$HOME/.pyenv}")
    for candidate in "$(command -v "python$version" 2>/dev/null || true)" \
        "$pyenv_root"/versions/"$version"*/bin/python"$version" \
        /usr/local/bin/python"$version" /usr/bin/python"$version"; do
        [ -n "$candidate" ] && [ -x "$candidate" ] || continue
        if "$candidate" -c "import sys, venv; sys.exit(sys.version_info[:2] != tuple(map(int, '$version'.split('.'))))" 2>/dev/null; then
            echo "$candidate"
            return 0
        fi
    done
    return 1
}

pin_for() {
    case "$("$1" -c 'import sys; print("%d.%d" % sys.version_info[:2])')" in
        3.13) echo "$PIN_313" ;;
        3.11) echo "$PIN_311" ;;
        *) return 1 ;;
    esac
}

if [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c "import sys" 2>/dev/null; then
    pin=$(pin_for "$VENV/bin/python" || true)
    if [ -n "$pin" ] && [ "$(cat "$VENV/.bpy.stamp" 2>/dev/null)" = "$pin" ]; then
        exit 0
    fi
fi

if [ -n "${BLENDER_PYTHON:-}" ]; then
    python=$BLENDER_PYTHON
else
    python=$(find_python 3.13 || find_python 3.11 || true)
fi
if [ -z "$python" ] || ! pin=$(pin_for "$python"); then
    echo "make blender: the Blender interop test needs CPython 3.13 (bpy 5.2) or 3.11 (bpy 5.0) with the venv module;" \
        "none found (tried python3.13, python3.11 on PATH, pyenv's versions, /usr/bin). Install one (pyenv install 3.13)" \
        "or name one with BLENDER_PYTHON=/path/to/python3.13." >&2
    exit 1
fi
echo "make blender: $pin into $VENV with $python"
rm -rf "$VENV"
"$python" -m venv "$VENV"
"$VENV/bin/python" -m pip install --disable-pip-version-check --no-input -q "$pin"
"$VENV/bin/python" -c "import bpy" >/dev/null
echo "$pin" > "$VENV/.bpy.stamp"
