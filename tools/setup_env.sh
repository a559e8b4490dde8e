#!/usr/bin/env bash
# Create or refresh the project's Python environment in .venv/ (idempotent).
#
#  1. .venv/ with CPython 3.11 (python3.11 -m venv), if missing or broken;
#  2. the pinned wheels of requirements.txt (ROS 2 Jazzy from PyPI, numpy, ...);
#  3. the interface package msg_defs/ (airbrake_msgs), generated with rosidl by
#     plain CMake in build/msg_defs and installed into the venv prefix, so that
#     `import airbrake_msgs.msg` works in .venv/bin/python with no extra env vars;
#  4. when ../shared/ros2-tools is there: the upstream Jazzy ros2 CLI, launch, launch_ros,
#     launch_testing(_ros) and rosidl_runtime_py wheels, and composition_interfaces built
#     like msg_defs/ (its README); skipped with a log line when the folder is missing;
#  5. airbrake_ros itself, editable (pip install -e . --no-deps), which puts the
#     console scripts into .venv/bin/ (linked into .venv/lib/airbrake_ros/ too, where
#     `ros2 run airbrake_ros <exe>` looks), and the MPC's numba kernels compiled into
#     their cache;
#  6. .venv/setup.bash, local_setup.{sh,bash}: the venv as a ROS 2 underlay, what
#     /opt/ros/jazzy/setup.bash is on a full installation (`source .venv/setup.bash`,
#     then `colcon build`; colcon's install/setup.bash sources it again).
#
# Each step writes a stamp (.venv/.airbrake-stamps/<step>) holding the content
# hash of its inputs; a step whose hash is unchanged is skipped, so a run with
# nothing changed only checks the stamps and runs a quick import check.
#
# Environment knobs: PYTHON (interpreter used to create the venv, default
# python3.11), AIRBRAKE_VENV (default <repo>/.venv), AIRBRAKE_SETUP_FORCE=1
# (redo every step), AIRBRAKE_SETUP_JOBS (parallel build jobs), AIRBRAKE_ROS2_TOOLS
# (default <repo>/../shared/ros2-tools).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

PYTHON="${PYTHON:-python3.11}"
VENV="${AIRBRAKE_VENV:-$ROOT/.venv}"
STAMPS="$VENV/.airbrake-stamps"
MSG_SRC="$ROOT/msg_defs"
MSG_BUILD="$ROOT/build/msg_defs"
FIX_CMAKE="$MSG_SRC/cmake/fix_wheel_include_dirs.cmake"
ROS2_TOOLS="${AIRBRAKE_ROS2_TOOLS:-$ROOT/../shared/ros2-tools}"
JOBS="${AIRBRAKE_SETUP_JOBS:-$(nproc 2>/dev/null || echo 2)}"
FORCE="${AIRBRAKE_SETUP_FORCE:-0}"

# Build tooling of the venv itself (pip freeze leaves these out of requirements.txt).
# setuptools 68.1.2 is what ROS 2 Jazzy's reference platform (Ubuntu 24.04) ships;
# wheel is needed by that setuptools for PEP 660 editable installs.
BOOTSTRAP_PKGS=(pip==26.3 setuptools==68.1.2 wheel==0.45.1)

PIP_FLAGS=(--disable-pip-version-check --no-input --progress-bar off)

log() { printf '[setup_env] %s\n' "$*" >&2; }
die() { printf '[setup_env] ERROR: %s\n' "$*" >&2; exit 1; }

# One setup at a time (make demo and make test may run side by side).
mkdir -p "$ROOT/build"
: > "$ROOT/build/COLCON_IGNORE"  # never crawl build products
exec 9>"$ROOT/build/.setup_env.lock"
if command -v flock >/dev/null 2>&1; then
    flock 9
fi

# hash_inputs TAG FILE...: sha256 over TAG and the names and contents of FILEs.
hash_inputs() {
    local tag="$1"; shift
    {
        printf '%s\n' "$tag"
        local f
        for f in "$@"; do
            if [[ -f "$f" ]]; then
                printf '%s ' "${f#"$ROOT"/}"
                sha256sum < "$f"
            else
                printf '%s missing\n' "${f#"$ROOT"/}"
            fi
        done
    } | sha256sum | cut -d' ' -f1
}

# Files of a directory tree, sorted, without caches.
tree_files() {
    [[ -d "$1" ]] || return 0
    find "$1" -type f ! -name '*.pyc' ! -path '*/__pycache__/*' ! -name '*~' \
        -print | LC_ALL=C sort
}

# run_logged LOG CMD...: append CMD's output to LOG; on failure show its tail and stop.
run_logged() {
    local logfile="$1"; shift
    printf '\n$ %s\n' "$*" >> "$logfile"
    if ! "$@" >> "$logfile" 2>&1; then
        tail -n 40 "$logfile" >&2
        die "failed: $* (full log: ${logfile#"$ROOT"/})"
    fi
}

stamp_ok() { [[ "$FORCE" != 1 && -f "$STAMPS/$1" && "$(cat "$STAMPS/$1")" == "$2" ]]; }
stamp_write() { mkdir -p "$STAMPS"; printf '%s\n' "$2" > "$STAMPS/$1"; }

# ---------------------------------------------------------------- 1. venv
venv_ok() {
    [[ -x "$VENV/bin/python" ]] || return 1
    grep -Eq '^version *= *3\.11\.' "$VENV/pyvenv.cfg" 2>/dev/null || return 1
    # The interpreter the venv points to must still exist.
    "$VENV/bin/python" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' \
        >/dev/null 2>&1
}

if ! venv_ok; then
    command -v "$PYTHON" >/dev/null 2>&1 \
        || die "$PYTHON not found (CPython 3.11 is required; set PYTHON=/path/to/python3.11)"
    "$PYTHON" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' \
        || die "$PYTHON is not CPython 3.11 (the ROS 2 Jazzy wheels are cp311)"
    if [[ -e "$VENV" ]]; then
        # Only ever delete something that is a virtual environment (or empty).
        if [[ -f "$VENV/pyvenv.cfg" ]] || [[ -d "$VENV" && -z "$(ls -A "$VENV")" ]]; then
            log "removing unusable $VENV ($(grep -E '^version' "$VENV/pyvenv.cfg" 2>/dev/null || echo 'no pyvenv.cfg'))"
            rm -rf "$VENV"
        else
            die "$VENV exists but is not a virtual environment; move it away"
        fi
    fi
    log "creating $VENV with $("$PYTHON" -c 'import sys; print(sys.executable, sys.version.split()[0])')"
    "$PYTHON" -m venv "$VENV" \
        || die "python3.11 -m venv failed (on Debian: apt-get install python3.11-venv python3.11-dev)"
fi

VPY="$VENV/bin/python"
# The environment of every build step below: tools and CMake configs of the venv.
export VIRTUAL_ENV="$VENV"
export PATH="$VENV/bin:$PATH"
export CMAKE_PREFIX_PATH="$VENV"
export AMENT_PREFIX_PATH="$VENV"
unset PYTHONHOME

# ---------------------------------------------------------------- 2. wheels
REQ_KEY="$(hash_inputs "reqs|$VENV|$(cat "$VENV/pyvenv.cfg")|${BOOTSTRAP_PKGS[*]}" \
    "$ROOT/requirements.txt")"
if ! stamp_ok requirements "$REQ_KEY"; then
    log "installing pinned requirements (requirements.txt)"
    rm -f "$STAMPS/requirements" "$STAMPS/msg_defs" "$STAMPS/editable"
    : > "$ROOT/build/pip-requirements.log"
    t0=$SECONDS
    run_logged "$ROOT/build/pip-requirements.log" \
        "$VPY" -m pip install "${PIP_FLAGS[@]}" "${BOOTSTRAP_PKGS[@]}"
    run_logged "$ROOT/build/pip-requirements.log" \
        "$VPY" -m pip install "${PIP_FLAGS[@]}" -r "$ROOT/requirements.txt" "${BOOTSTRAP_PKGS[@]:1}"
    run_logged "$ROOT/build/pip-requirements.log" "$VPY" -m pip check
    log "requirements installed in $((SECONDS - t0)) s"
    stamp_write requirements "$REQ_KEY"
else
    log "requirements: up to date"
fi

# cmake_interfaces NAME SRC: generate the interface package in SRC with rosidl by plain
# CMake in build/NAME and install it into the venv prefix; what a previous build of it
# installed is removed first (its manifest), so deleted interfaces do not linger.
cmake_interfaces() {
    local name="$1" src="$2" build="$ROOT/build/$1" manifest="$STAMPS/$1.manifest"
    local logfile="$ROOT/build/$1.log"
    if [[ -f "$manifest" ]]; then
        while IFS= read -r f; do
            [[ "$f" == "$VENV"/* ]] && rm -f -- "$f"
        done < "$manifest"
        rm -f "$manifest"
    fi
    rm -rf "$build"
    : > "$logfile"
    run_logged "$logfile" cmake -S "$src" -B "$build" \
        -DCMAKE_BUILD_TYPE=Release \
        -DCMAKE_INSTALL_PREFIX="$VENV" \
        -DCMAKE_PREFIX_PATH="$VENV" \
        -DPython3_EXECUTABLE="$VPY" \
        -DPython3_FIND_VIRTUALENV=ONLY \
        -DCMAKE_PROJECT_INCLUDE="$FIX_CMAKE" \
        -DBUILD_TESTING=OFF
    run_logged "$logfile" cmake --build "$build" -j "$JOBS"
    run_logged "$logfile" cmake --install "$build"
    mkdir -p "$STAMPS"
    cp "$build/install_manifest.txt" "$manifest"
}

# ---------------------------------------------------------------- 3. airbrake_msgs
mapfile -t MSG_FILES < <(tree_files "$MSG_SRC")
MSG_KEY="$(hash_inputs "msgs|$REQ_KEY|$ROOT" "${MSG_FILES[@]}")"
if ! stamp_ok msg_defs "$MSG_KEY"; then
    log "building msg_defs (airbrake_msgs) with rosidl in ${MSG_BUILD#"$ROOT"/}"
    rm -f "$STAMPS/msg_defs"
    t0=$SECONDS
    cmake_interfaces msg_defs "$MSG_SRC"
    log "msg_defs built and installed in $((SECONDS - t0)) s"
    stamp_write msg_defs "$MSG_KEY"
else
    log "airbrake_msgs: up to date"
fi

# ---------------------------------------------------------------- 4. ROS 2 tools
# The ros2 CLI, launch and launch_testing are not on the registry (../shared/ros2-tools/
# README.md): installed when that folder is there; the tests that need them skip otherwise.
if [[ -d "$ROS2_TOOLS/wheels" ]]; then
    mapfile -t TOOL_FILES < <(tree_files "$ROS2_TOOLS/wheels"
                              tree_files "$ROS2_TOOLS/src/composition_interfaces")
    TOOLS_KEY="$(hash_inputs "ros2tools|$REQ_KEY|$ROOT" "$ROS2_TOOLS/requirements.txt" \
        "$FIX_CMAKE" "${TOOL_FILES[@]}")"
    if ! stamp_ok ros2_tools "$TOOLS_KEY"; then
        log "installing the ros2 CLI, launch and launch_testing from ${ROS2_TOOLS}"
        rm -f "$STAMPS/ros2_tools"
        t0=$SECONDS
        TOOLS_LOG="$ROOT/build/pip-ros2-tools.log"
        : > "$TOOLS_LOG"
        run_logged "$TOOLS_LOG" "$VPY" -m pip install "${PIP_FLAGS[@]}" --no-deps \
            --force-reinstall "$ROS2_TOOLS"/wheels/*.whl
        run_logged "$TOOLS_LOG" "$VPY" -m pip install "${PIP_FLAGS[@]}" \
            -r "$ROS2_TOOLS/requirements.txt"
        run_logged "$TOOLS_LOG" "$VPY" -m pip check
        # launch_ros imports composition_interfaces (srv/LoadNode, ...)
        cmake_interfaces composition_interfaces "$ROS2_TOOLS/src/composition_interfaces"
        log "ros2 tools installed in $((SECONDS - t0)) s"
        stamp_write ros2_tools "$TOOLS_KEY"
    else
        log "ros2 tools: up to date"
    fi
else
    log "ros2 tools: ${ROS2_TOOLS} not found: no ros2 CLI, launch or launch_testing in" \
        "the venv (the tests that need them skip)"
fi

# ---------------------------------------------------------------- 5. airbrake_ros (editable)
mapfile -t CONFIG_FILES < <(tree_files "$ROOT/config"; tree_files "$ROOT/resource")
PKG_KEY="$(hash_inputs "pkg|$REQ_KEY|$ROOT" \
    "$ROOT/setup.py" "$ROOT/setup.cfg" "$ROOT/package.xml" "${CONFIG_FILES[@]}")"
if ! stamp_ok editable "$PKG_KEY"; then
    log "installing airbrake_ros in editable mode"
    rm -f "$STAMPS/editable"
    # PEP 660 editable install (setuptools' editable_wheel): console scripts go to
    # .venv/bin/ from the entry points; setup.cfg's [develop]/[install] script dirs
    # only affect `setup.py develop|install` as run by colcon.
    : > "$ROOT/build/pip-editable.log"
    run_logged "$ROOT/build/pip-editable.log" \
        "$VPY" -m pip install "${PIP_FLAGS[@]}" --no-deps --no-build-isolation -e "$ROOT"
    stamp_write editable "$PKG_KEY"
else
    log "airbrake_ros (editable): up to date"
fi
# The MPC's numba kernels compiled once into their cache (airbrake_ros/core/control/
# __pycache__), so that the first test or node does not compile them (10-20 s); numba
# keys its cache on the source file's time stamp, and so does this step. Loading a
# valid cache takes a second or two; a missing numba is a log line (the Python loops).
KERNELS_PY="$ROOT/airbrake_ros/core/control/pilot_mpc_kernels.py"
KERNELS_KEY="$(hash_inputs "kernels|$REQ_KEY|$ROOT|$(stat -c %Y "$KERNELS_PY" 2>/dev/null)" \
    "$KERNELS_PY")"
if ! stamp_ok kernels "$KERNELS_KEY" \
        || ! compgen -G "$ROOT/airbrake_ros/core/control/__pycache__/pilot_mpc_kernels.qp_setup-*.nbi" \
            >/dev/null; then
    log "compiling the MPC kernels (numba, cached)"
    rm -f "$STAMPS/kernels"
    : > "$ROOT/build/kernels.log"
    run_logged "$ROOT/build/kernels.log" "$VPY" -m airbrake_ros.core.control.pilot_mpc_kernels
    log "$(tail -n 1 "$ROOT/build/kernels.log")"
    stamp_write kernels "$KERNELS_KEY"
else
    log "MPC kernels: compiled"
fi
# pip does not install data_files in editable mode: register airbrake_ros in the
# venv's ament index by hand (links, like colcon --symlink-install), so that
# ament_index_python finds its share dir with AMENT_PREFIX_PATH=.venv.
mkdir -p "$VENV/share/ament_index/resource_index/packages" "$VENV/share/airbrake_ros"
[[ -f "$VENV/share/ament_index/resource_index/packages/airbrake_ros" ]] \
    || : > "$VENV/share/ament_index/resource_index/packages/airbrake_ros"
ln -sfn "$ROOT/package.xml" "$VENV/share/airbrake_ros/package.xml"
if [[ -d "$ROOT/config" ]]; then
    ln -sfn "$ROOT/config" "$VENV/share/airbrake_ros/config"
fi
# the launch files one by one: `ros2 launch` looks for them without following a linked
# directory
[[ -L "$VENV/share/airbrake_ros/launch" ]] && rm -f "$VENV/share/airbrake_ros/launch"
mkdir -p "$VENV/share/airbrake_ros/launch"
find "$VENV/share/airbrake_ros/launch" -maxdepth 1 -type l -delete
for f in "$ROOT"/launch/*.py; do
    [[ -f "$f" ]] && ln -sfn "$f" "$VENV/share/airbrake_ros/launch/"
done
# ... and its executables where `ros2 run airbrake_ros <exe>` and launch_ros's
# Node(package='airbrake_ros') look: <prefix>/lib/airbrake_ros/ (links to .venv/bin/).
mkdir -p "$VENV/lib/airbrake_ros"
find "$VENV/lib/airbrake_ros" -maxdepth 1 -type l -delete
for ep in "$VENV"/lib/python3.11/site-packages/airbrake_ros-*.dist-info/entry_points.txt; do
    [[ -f "$ep" ]] || continue
    while IFS= read -r name; do
        ln -sfn "../../bin/$name" "$VENV/lib/airbrake_ros/$name"
    done < <(awk -F' *= *' '/^\[/{s = ($0 == "[console_scripts]")} s && NF == 2 {print $1}' "$ep")
done

# ---------------------------------------------------------------- 6. the venv as an underlay
# What /opt/ros/jazzy/{setup,local_setup}.{sh,bash} do on a full installation: the
# prefix in AMENT_PREFIX_PATH and CMAKE_PREFIX_PATH, its bin/ on PATH, the ROS
# variables. colcon chains every prefix of AMENT_PREFIX_PATH that has a local_setup.*
# into install/setup.bash, so the workspace's setup.bash brings the venv along.
write_if_changed() {  # FILE CONTENT
    [[ -f "$1" && "$(cat "$1")" == "$2" ]] || printf '%s\n' "$2" > "$1"
}
underlay_script() {
    printf '# generated by tools/setup_env.sh: the venv as a ROS 2 Jazzy underlay\n'
    printf "_airbrake_prefix='%s'\n" "$VENV"
    cat <<'SH'
_airbrake_prepend() {  # VAR VALUE: VALUE in front of the :-list VAR, unless it is in it
  eval "_airbrake_old=\${$1:-}"
  case ":$_airbrake_old:" in
    *":$2:"*) ;;
    *) eval "export $1=\"\$2\${_airbrake_old:+:\$_airbrake_old}\"" ;;
  esac
}
_airbrake_prepend AMENT_PREFIX_PATH "$_airbrake_prefix"
_airbrake_prepend CMAKE_PREFIX_PATH "$_airbrake_prefix"
_airbrake_prepend PATH "$_airbrake_prefix/bin"
export VIRTUAL_ENV="${VIRTUAL_ENV:-$_airbrake_prefix}"
export ROS_VERSION=2 ROS_PYTHON_VERSION=3 ROS_DISTRO=jazzy
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
unset _airbrake_old _airbrake_prefix
unset -f _airbrake_prepend
SH
}
write_if_changed "$VENV/local_setup.sh" "$(underlay_script)"
for script in local_setup.bash setup.sh setup.bash; do
    write_if_changed "$VENV/$script" "# generated by tools/setup_env.sh (see local_setup.sh)
. '$VENV/local_setup.sh'"
done

# ---------------------------------------------------------------- 7. check
# Run in a scrubbed environment: the venv must work with no extra variables.
env -i HOME="${HOME:-/root}" PATH="/usr/bin:/bin" LANG=C.UTF-8 \
    "$VPY" - "$VENV" "$ROOT" <<'PY' || die "environment check failed (AIRBRAKE_SETUP_FORCE=1 redoes every step)"
import importlib.metadata as md
import os
import sys

venv, root = sys.argv[1], sys.argv[2]

import airbrake_msgs.msg as m
from airbrake_msgs.msg import ValveCommand
from rclpy.serialization import deserialize_message, serialize_message

for name in ('ValveCommand', 'ControllerStatus', 'ValveState', 'StateEstimate'):
    getattr(m, name)

cmd = ValveCommand()
cmd.sequence = 42
cmd.u = -0.25
cmd.exhaust_duty = 0.25
cmd.mode = ValveCommand.MODE_NORMAL
cmd.controller = 'pid'
cmd.header.frame_id = 'chamber'
back = deserialize_message(serialize_message(cmd), ValveCommand)
assert back == cmd, (back, cmd)

import airbrake_ros
pkg_dir = os.path.dirname(os.path.realpath(airbrake_ros.__file__))
want = os.path.join(os.path.realpath(root), 'airbrake_ros')
assert pkg_dir == want, f'airbrake_ros imported from {pkg_dir}, expected {want}'

dist = md.distribution('airbrake_ros')
missing = [ep.name for ep in dist.entry_points if ep.group == 'console_scripts'
           and not os.access(os.path.join(venv, 'bin', ep.name), os.X_OK)]
assert not missing, f'console scripts missing from {venv}/bin: {missing}'

os.environ['AMENT_PREFIX_PATH'] = venv
from ament_index_python.packages import get_package_share_directory
for pkg in ('airbrake_ros', 'airbrake_msgs'):
    share = get_package_share_directory(pkg)
    assert os.path.isfile(os.path.join(share, 'package.xml')), share
PY
log "environment OK ($VENV)"
