# shellcheck shell=bash
# Source this file (bash) to use the project's environment on the wheel route:
#     source scripts/env.sh
# It activates .venv, sources ros2_ws/install/setup.bash and fixes what the
# ROS 2 wheels need: the venv prefix on AMENT_PREFIX_PATH (the workspace
# setup script replaces it) and the wheels' libraries on LD_LIBRARY_PATH.
# Run `make setup` (scripts/setup.sh) first.

_photonic_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ ! -f "$_photonic_root/.venv/bin/activate" ] \
        || [ ! -f "$_photonic_root/ros2_ws/install/setup.bash" ]; then
    echo "scripts/env.sh: environment not set up, run 'make setup' first" >&2
    unset _photonic_root
    return 1 2>/dev/null || exit 1
fi

# The activate and colcon scripts read unset variables: relax nounset.
_photonic_flags="$-"
set +u

# shellcheck disable=SC1091
source "$_photonic_root/.venv/bin/activate"
# shellcheck disable=SC1091
source "$_photonic_root/ros2_ws/install/setup.bash"

# ament_index_python and CMake look for the ROS wheels' packages under the
# venv prefix; install/setup.bash set AMENT_PREFIX_PATH to the workspace only.
case ":${AMENT_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$VIRTUAL_ENV" ;;
esac

# The wheels keep their shared libraries in the venv's lib/ and in
# site-packages/ros_*.libs. Their .pth bootstrapper re-executes every python
# process to add these; set them here once (also for non-python programs such
# as fast-discovery-server) and tell the bootstrapper it is done.
_photonic_site="$VIRTUAL_ENV/lib/python$(python -c 'import sys; print("%d.%d" % sys.version_info[:2])')/site-packages"
for _photonic_dir in "$VIRTUAL_ENV/lib" "$_photonic_site"/ros_*.libs; do
    [ -d "$_photonic_dir" ] || continue
    case ":${LD_LIBRARY_PATH:-}:" in
        *":$_photonic_dir:"*) ;;
        *) export LD_LIBRARY_PATH="${LD_LIBRARY_PATH:+$LD_LIBRARY_PATH:}$_photonic_dir" ;;
    esac
done
# colcon's setup leaves an empty entry (= the current directory): drop it.
LD_LIBRARY_PATH="$(printf '%s' "$LD_LIBRARY_PATH" | tr -s ':' | sed -e 's/^://' -e 's/:$//')"
export LD_LIBRARY_PATH _ROS_WHEELS_BOOTSTRAP_COMPLETE=1

# The project's command-line tool, photonic (installed like any ros2 run executable).
case ":$PATH:" in
    *":$_photonic_root/ros2_ws/install/photonic_cli/lib/photonic_cli:"*) ;;
    *) export PATH="$_photonic_root/ros2_ws/install/photonic_cli/lib/photonic_cli:$PATH" ;;
esac

export ROS_VERSION=2 ROS_PYTHON_VERSION=3 ROS_DISTRO=jazzy
# Fast DDS is the only middleware the wheels ship; name it explicitly.
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Discovery on this machine through the project's Fast DDS profile, which also
# sizes the shared-memory transport for big meshes (README "Middleware"). The
# rmw's LOCALHOST range would add a default shared-memory transport beside the
# profile's, so the range becomes SYSTEM_DEFAULT. A profile of your own, or
# another range (SUBNET for a graph over several machines), is left alone.
if [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" ] \
        && [ "${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}" = LOCALHOST ]; then
    export FASTRTPS_DEFAULT_PROFILES_FILE="$_photonic_root/ros2_ws/src/photonic_ros/config/fastdds_localhost.xml"
    export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
fi

case "$_photonic_flags" in *u*) set -u ;; esac
unset _photonic_root _photonic_flags _photonic_site _photonic_dir
