#!/bin/sh
# What `make setup` needs from the system, checked before anything is built, by group
# (tools/check_system.sh GROUP..., all missing packages of all groups reported at once):
#   python   Python >= pyproject's requires-python, with venv and ensurepip
#   host     gcc and make (the host build of the generated C)
#   rv32     RISC-V cross gcc, picolibc, QEMU (the rv32 build)
# A missing Debian package is installed with apt-get --no-install-recommends when this runs as
# root (CI, a container). Otherwise nothing is installed: it prints the exact command to run
# and exits 1. It never calls sudo. PYTHON names the interpreter (default python3).
set -eu
PYTHON=${PYTHON:-python3}
cd "$(dirname "$0")/.."

missing=""
need() { # need PACKAGE PROBE...: PACKAGE is missing unless the probe command succeeds
  pkg=$1; shift
  if ! "$@" >/dev/null 2>&1; then missing="$missing $pkg"; fi
}

probe() {
  case $1 in
    python)
      before=$missing
      need python3 command -v "$PYTHON"
      if [ "$missing" = "$before" ]; then  # there is a Python to ask
        floor=$(sed -n 's/^requires-python *= *">=\([0-9.]*\)".*/\1/p' pyproject.toml)
        if ! "$PYTHON" -c "import sys; sys.exit(sys.version_info < tuple(map(int, '$floor'.split('.'))))"; then
          echo "error: $PYTHON is Python $("$PYTHON" -c 'import platform; print(platform.python_version())'), d2d-deploy needs >= $floor:" \
               "install a newer one and run: make setup PYTHON=/path/to/python3.X" >&2
          exit 1
        fi
        need python3-venv "$PYTHON" -c "import ensurepip, venv"
      fi ;;
    host)
      need gcc command -v gcc
      need make command -v make ;;
    rv32)
      need gcc-riscv64-unknown-elf command -v riscv64-unknown-elf-gcc
      need picolibc-riscv64-unknown-elf test -d /usr/lib/picolibc/riscv64-unknown-elf
      need qemu-system-misc command -v qemu-system-riscv32 ;;
    *)
      echo "usage: $0 python|host|rv32..." >&2; exit 2 ;;
  esac
}

probe_all() {
  for group in "$@"; do probe "$group"; done
}

[ $# -gt 0 ] || probe usage
probe_all "$@"
[ -z "$missing" ] && exit 0
if [ "$(id -u)" != 0 ]; then
  echo "error: missing system packages:$missing (for: $*). Install them, then run make again:" >&2
  echo "  sudo apt-get update && sudo apt-get install -y --no-install-recommends$missing" >&2
  exit 1
fi
echo "installing system packages:$missing"
apt-get update -qq
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing
wanted=$missing
missing=""
probe_all "$@"
if [ -n "$missing" ]; then
  echo "error: installed$wanted, but still missing:$missing (see the probes in $0)" >&2
  exit 1
fi
