#!/usr/bin/env bash
# hhbus ROS 2 environment: the venv, the colcon install of ros2_ws, Fast DDS.
#
#   source tools/env.sh          # this shell gets the environment
#   tools/env.sh CMD [ARGS...]   # run one command in it (exit status is CMD's)
#
# Sets PATH/VIRTUAL_ENV (the venv), AMENT_PREFIX_PATH, CMAKE_PREFIX_PATH, PYTHONPATH
# and LD_LIBRARY_PATH (venv prefix + ros2_ws/install via its local_setup.sh),
# RMW_IMPLEMENTATION=rmw_fastrtps_cpp, ROS_DISTRO=jazzy, FASTRTPS_DEFAULT_PROFILES_FILE (the
# loopback-only DDS profile) with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
# (each only if not already set, except ROS_DISTRO). It also sets
# LD_LIBRARY_PATH for the wheels itself and _ROS_WHEELS_BOOTSTRAP_COMPLETE=1, so the
# ros_wheels_bootstrapper .pth does not re-execute every Python process (a node
# started as a subprocess keeps its pid and its arguments).
# Does not run the setup: ./hhbus and make do that (tools/setup.sh).

_hhbus_env_main() {
    local root venv site d ld
    root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
    venv="${HHBUS_VENV:-$root/.venv}"
    if [[ ! -x "$venv/bin/python" || ! -f "$root/ros2_ws/install/local_setup.sh" ]]; then
        echo "hhbus: environment not set up; run tools/setup.sh (or make setup) first" >&2
        return 1
    fi
    export HHBUS_ROOT="$root"
    export VIRTUAL_ENV="$venv"
    case ":$PATH:" in *":$venv/bin:"*) ;; *) export PATH="$venv/bin:$PATH" ;; esac
    site="$venv/lib/python3.11/site-packages"
    ld="$venv/lib"
    for d in "$site"/ros_*.libs; do [[ -d "$d" ]] && ld="$ld:$d"; done
    case ":${LD_LIBRARY_PATH:-}:" in
        *":$venv/lib:"*) ;;
        *) export LD_LIBRARY_PATH="$ld${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" ;;
    esac
    export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1
    case ":${AMENT_PREFIX_PATH:-}:" in
        *":$venv:"*) ;;
        *) export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
    esac
    case ":${CMAKE_PREFIX_PATH:-}:" in
        *":$venv:"*) ;;
        *) export CMAKE_PREFIX_PATH="$venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}" ;;
    esac
    export ROS_DISTRO=jazzy
    export ROS_VERSION=2
    export ROS_PYTHON_VERSION=3
    export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
    # Every DDS socket binds 127.0.0.1 (issue 30, hhbus_bringup/network.py): the Fast DDS profile
    # config/fastdds_loopback.xml (UDPv4 allowlist 127.0.0.1 + shared memory, builtin transports
    # off, unicast discovery on the loopback), unless the user set a profile of their own. With it
    # the discovery range must not be LOCALHOST (rmw_fastrtps then adds a UDP transport on every
    # interface): SYSTEM_DEFAULT lets the profile decide. The network is reached with
    # `./hhbus run --network ADDR|SUBNET|IFACE` (docs/ros_conventions.md).
    local profile="$root/config/fastdds_loopback.xml"
    if [[ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" || "${FASTRTPS_DEFAULT_PROFILES_FILE}" == "$profile" ]]; then
        export FASTRTPS_DEFAULT_PROFILES_FILE="$profile"
        case "${ROS_AUTOMATIC_DISCOVERY_RANGE:-}" in
            ""|LOCALHOST) export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT ;;
        esac
    else
        export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
    fi
    export PYTHONUNBUFFERED=1
    # colcon's local_setup.sh prepends install/<pkg> to AMENT_PREFIX_PATH,
    # install/<pkg>/lib/python3.11/site-packages (and the symlinked build dirs) to
    # PYTHONPATH, and install/hhbus_msgs/lib to LD_LIBRARY_PATH.
    local had_u=0
    [[ $- == *u* ]] && had_u=1 && set +u
    COLCON_CURRENT_PREFIX="$root/ros2_ws/install"
    # shellcheck disable=SC1091
    . "$root/ros2_ws/install/local_setup.sh"
    unset COLCON_CURRENT_PREFIX
    [[ $had_u -eq 1 ]] && set -u
    return 0
}

if [[ "${BASH_SOURCE[0]}" != "$0" ]]; then
    # sourced
    _hhbus_env_main
    _hhbus_env_rc=$?
    unset -f _hhbus_env_main
    # shellcheck disable=SC2317
    return $_hhbus_env_rc 2>/dev/null || true
else
    _hhbus_env_main || exit 1
    if [[ $# -eq 0 ]]; then
        echo "usage: tools/env.sh CMD [ARGS...]   or   source tools/env.sh" >&2
        exit 2
    fi
    exec "$@"
fi
