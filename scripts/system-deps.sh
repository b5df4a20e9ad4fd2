#!/usr/bin/env bash
# System libraries for MuJoCo's off-screen rendering: EGL (default back end) and OSMesa
# (software fallback), and a C compiler for the package's compiled kernels (mbmf/_native.c,
# Config.gp_kernels="native"). Installs the Debian packages when one is missing and apt-get
# is usable as root; otherwise prints what to install and carries on.
set -euo pipefail
need=()
ldconfig -p 2>/dev/null | grep -q 'libEGL.so' || need+=(libegl1)
ldconfig -p 2>/dev/null | grep -q 'libOSMesa.so' || need+=(libosmesa6)
ldconfig -p 2>/dev/null | grep -q 'libGL.so' || need+=(libgl1)
command -v cc >/dev/null 2>&1 || command -v gcc >/dev/null 2>&1 || need+=(gcc)
if [ ${#need[@]} -eq 0 ]; then
  exit 0
fi
if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  echo "installing ${need[*]} (off-screen rendering, compiled kernels)"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null
else
  echo "warning: missing ${need[*]}; install them (Debian/Ubuntu: apt-get install ${need[*]})" >&2
  echo "         to render the filmstrips (the EGL/OSMesa/GL libraries) and to build" >&2
  echo "         gp_kernels='native' (gcc); everything else works without them." >&2
fi
