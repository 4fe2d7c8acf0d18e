#!/usr/bin/env bash
# One-shot, idempotent set-up of the development environment:
#   .venv/ (repo root) with the pinned dependencies (requirements.txt + constraints.txt)
#   and an editable install of graph_opt, whose console scripts are made runnable
#   both as .venv/bin/<exe> and as .venv/lib/graph_opt/<exe> (ament/ros2-run layout).
# Env overrides: PYTHON (interpreter used to create the venv, default python3),
#                VENV (default <repo>/.venv).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

PYTHON="${PYTHON:-python3}"
VENV="${VENV:-$ROOT/.venv}"
PKG=graph_opt

export PIP_NO_INPUT=1
export PIP_DISABLE_PIP_VERSION_CHECK=1

log() { printf '[setup] %s\n' "$*"; }

if ! command -v "$PYTHON" >/dev/null 2>&1; then
    echo "[setup] error: '$PYTHON' not found (set PYTHON=/path/to/python3.10+)" >&2
    exit 1
fi
if ! "$PYTHON" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 10) else 1)'; then
    echo "[setup] error: $("$PYTHON" --version 2>&1) is too old; need Python >= 3.10" >&2
    exit 1
fi

# A venv whose interpreter no longer runs (e.g. the base Python moved) is rebuilt.
if [ -e "$VENV" ] && ! "$VENV/bin/python" -c 'import sys' >/dev/null 2>&1; then
    log "existing $VENV is broken; recreating it"
    rm -rf "$VENV"
fi
if [ ! -x "$VENV/bin/python" ]; then
    log "creating $VENV with $("$PYTHON" --version 2>&1)"
    "$PYTHON" -m venv "$VENV"
fi
PY="$VENV/bin/python"

log 'upgrading pip / setuptools (pinned by constraints.txt)'
"$PY" -m pip install --progress-bar off --upgrade pip setuptools -c constraints.txt

log 'installing requirements.txt (constrained by constraints.txt)'
"$PY" -m pip install --progress-bar off -r requirements.txt -c constraints.txt

log "installing $PKG (editable)"
# --no-build-isolation: build with the venv's pinned setuptools instead of fetching
# the newest one into a throw-away build env; --no-deps: deps come from the pins above.
"$PY" -m pip install --progress-bar off --no-deps --no-build-isolation -e .

log 'making console scripts available in .venv/bin and .venv/lib/graph_opt'
"$PY" - "$VENV" "$PKG" <<'PYEOF'
import os
import stat
import sys
from importlib import metadata

venv, pkg = sys.argv[1], sys.argv[2]
bin_dir = os.path.join(venv, 'bin')
lib_dir = os.path.join(venv, 'lib', pkg)
os.makedirs(lib_dir, exist_ok=True)
python = os.path.join(venv, 'bin', 'python')

dist = metadata.distribution(pkg)
scripts = [ep for ep in dist.entry_points if ep.group == 'console_scripts']
if not scripts:
    sys.exit(f'[setup] error: {pkg} declares no console_scripts')


def usable(path):
    return os.path.isfile(path) and os.access(path, os.X_OK)


for ep in scripts:
    in_bin = os.path.join(bin_dir, ep.name)
    in_lib = os.path.join(lib_dir, ep.name)
    if usable(in_bin) and usable(in_lib):
        continue
    if usable(in_bin) or usable(in_lib):
        have, want = (in_bin, in_lib) if usable(in_bin) else (in_lib, in_bin)
        if os.path.lexists(want):
            os.remove(want)
        os.symlink(os.path.relpath(os.path.realpath(have), os.path.dirname(want)), want)
        print(f'[setup]   {want} -> {have}')
        continue
    # Neither exists: write a minimal wrapper for both places.
    module, _, attr = ep.value.partition(':')
    body = (
        f'#!{python}\n'
        'import sys\n'
        f'from {module} import {attr.strip()} as _main\n'
        "if __name__ == '__main__':\n"
        '    sys.exit(_main())\n'
    )
    for path in (in_bin, in_lib):
        if os.path.lexists(path):
            os.remove(path)
        with open(path, 'w') as fh:
            fh.write(body)
        os.chmod(path, os.stat(path).st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
        print(f'[setup]   wrote wrapper {path}')
PYEOF

# Editable (PEP 660) installs skip setup.py's data_files, so register the package in the
# venv's ament index by hand, with symlinks back into the work tree (like colcon
# --symlink-install). With AMENT_PREFIX_PATH=$VENV (scripts/test.sh sets it),
# ament_index_python's get_package_share_directory('graph_opt') -> $VENV/share/graph_opt.
log "registering $PKG in the venv's ament index"
mkdir -p "$VENV/share/ament_index/resource_index/packages" "$VENV/share/$PKG"
: > "$VENV/share/ament_index/resource_index/packages/$PKG"
ln -sfn "$ROOT/package.xml" "$VENV/share/$PKG/package.xml"
ln -sfn "$ROOT/config" "$VENV/share/$PKG/config"
ln -sfn "$ROOT/launch" "$VENV/share/$PKG/launch"
ln -sfn "$ROOT/rviz" "$VENV/share/$PKG/rviz"

log 'checking that the ROS 2 / numeric stack imports'
"$PY" -c 'import rclpy, std_msgs.msg, geometry_msgs.msg, nav_msgs.msg, visualization_msgs.msg, diagnostic_msgs.msg, numpy, scipy, rosbags, mcap, zstandard, lz4, gtsam, evo.core.metrics'

log "done: $("$PY" --version 2>&1) in $VENV"
