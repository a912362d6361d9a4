#!/usr/bin/env bash
# Builds YARP's own `yarpserver` and `yarp` tools from the yarp-middleware 3.5.0 source
# distribution on the package index, into a cache outside the checkout, for the tests that
# use the real YARP as the peer of graspaff's YARP transport (tests/runtime/yarp/). The
# runtime never needs YARP: only these tests do, and they skip with the reason without it.
#
#   bash tests/support/yarp/build_yarp.sh [CACHE]     (default $GRASPAFF_YARP_CACHE or
#                                                 ~/.cache/graspaff/yarp-3.5.0)
#
# Leaves CACHE/bin/yarpserver and CACHE/bin/yarp; prints one line and exits 1 on failure
# (the full log is CACHE/build.log). About 10 minutes on 2 cores; runs under `nice`.
# setup.py of the sdist needs ACE, so CMake is driven directly with ACE skipped. GCC 12 needs
# the -include flags: YARP 3.5 forgot those standard headers.
set -euo pipefail
cache="${1:-${GRASPAFF_YARP_CACHE:-$HOME/.cache/graspaff/yarp-3.5.0}}"
python="${PYTHON:-python3}"
if [ -x "$cache/bin/yarpserver" ] && [ -x "$cache/bin/yarp" ]; then
  exit 0
fi
mkdir -p "$cache"
log="$cache/build.log"
: >"$log"
fail() { echo "build_yarp: $1 (log: $log)" >&2; exit 1; }
for tool in cmake ninja g++; do
  command -v "$tool" >/dev/null 2>&1 || fail "$tool is missing"
done
cd "$cache"
# A private venv holds YCM (YARP's CMake modules) so nothing is installed into the project's.
if [ ! -x venv/bin/python ]; then
  "$python" -m venv venv >>"$log" 2>&1 || fail "cannot create a venv"
fi
venv/bin/pip install -q ycm_cmake_modules >>"$log" 2>&1 || fail "cannot install ycm_cmake_modules"
ycm_dir="$(venv/bin/python - <<'PY'
import pathlib, ycm_cmake_modules
root = pathlib.Path(ycm_cmake_modules.__file__).parent
print(root / "share" / "cmake" / "YCM")
PY
)" || fail "cannot locate YCM"
[ -d "$ycm_dir" ] || fail "YCM not found at $ycm_dir"
if [ ! -d yarp_middleware-3.5.0 ]; then
  venv/bin/pip download -q --no-deps --no-binary yarp-middleware yarp-middleware==3.5.0 -d . >>"$log" 2>&1 \
    || fail "cannot download the yarp-middleware 3.5.0 sdist"
  tar xzf yarp_middleware-3.5.0.tar.gz >>"$log" 2>&1 || fail "cannot unpack the sdist"
fi
flags="-include utility -include cstdint -include limits -include iterator -include sstream -include algorithm"
nice -n 15 cmake -S yarp_middleware-3.5.0 -B yarp-out -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DYCM_DIR="$ycm_dir" -DSKIP_ACE=ON \
  -DYARP_COMPILE_BINDINGS=OFF -DYARP_COMPILE_GUIS=OFF -DYARP_COMPILE_TESTS=OFF \
  -DYARP_COMPILE_EXAMPLES=OFF -DYARP_COMPILE_UNMAINTAINED=OFF \
  -DYARP_COMPILE_DEVICE_PLUGINS=OFF -DYARP_COMPILE_CARRIER_PLUGINS=OFF \
  -DYARP_COMPILE_libYARP_math=OFF \
  -DCMAKE_CXX_FLAGS="$flags" >>"$log" 2>&1 || fail "cmake configure failed"
nice -n 15 ninja -C yarp-out -j 2 yarpserver yarp >>"$log" 2>&1 || fail "ninja build failed"
mkdir -p bin
for tool in yarpserver yarp; do
  found="$(find yarp-out -type f -name "$tool" -perm -u+x | head -n 1)"
  [ -n "$found" ] || fail "$tool not produced"
  ln -sf "$cache/$found" "bin/$tool"
done
echo "build_yarp: built $cache/bin/yarpserver and $cache/bin/yarp"
