#!/usr/bin/env bash
# System libraries for MuJoCo's off-screen rendering: EGL (default back end) and OSMesa
# (software fallback). Installs the Debian packages when a library is missing and apt-get is
# usable as root; otherwise prints what to install and carries on.
set -euo pipefail
need=()
ldconfig -p 2>/dev/null | grep -q 'libEGL.so' || need+=(libegl1)
ldconfig -p 2>/dev/null | grep -q 'libOSMesa.so' || need+=(libosmesa6)
ldconfig -p 2>/dev/null | grep -q 'libGL.so' || need+=(libgl1)
if [ ${#need[@]} -eq 0 ]; then
  exit 0
fi
if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  echo "installing ${need[*]} (off-screen rendering)"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null
else
  echo "warning: missing ${need[*]}; install them (Debian/Ubuntu: apt-get install ${need[*]})" >&2
  echo "         to render the filmstrips; everything else works without them." >&2
fi
