# Sourced by the scripts that run INSIDE the vcan VM (busybox ash): what they all check first.

# usage_or_exit GOT WANT "ARG …": exits 2 with the usage line unless GOT (the script's $#)
# is WANT.
usage_or_exit() {
  if [ "$1" -ne "$2" ]; then
    echo "usage: $0 $3" >&2
    exit 2
  fi
}

# The VM creates vcan0 before running a script; without it every step fails obscurely.
require_vcan0() {
  if ! ip link show vcan0 >/dev/null 2>&1; then
    echo "FAIL: no vcan0 inside the VM (interfaces: $(ls /sys/class/net | tr '\n' ' '))" >&2
    exit 3
  fi
}
