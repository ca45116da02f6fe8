#!/usr/bin/env bash
# Idempotent set-up for a fresh Debian machine: Embree and the DejaVu font (for PNG figures)
# from apt, the MuJoCo 3.17.0 shared library from the PyPI wheel (mujoco-rs 7.0.0 checks that
# exact version at model load), and the Python C3D and BVH readers the end-to-end tests use. Safe to
# run again: it does nothing when everything is already in place.
set -euo pipefail
cd "$(dirname "$0")/.."

MUJOCO_VERSION=3.17.0
LIBDIR="$PWD/third_party/mujoco/lib"

need_apt=()
[ -f /usr/include/embree3/rtcore.h ] || need_apt+=(libembree-dev)
command -v pkg-config >/dev/null || need_apt+=(pkg-config)
[ -f /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ] || need_apt+=(fonts-dejavu-core)
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: installing ${need_apt[*]} (apt)"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

if [ ! -f "$LIBDIR/libmujoco.so.$MUJOCO_VERSION" ]; then
  echo "setup: fetching MuJoCo $MUJOCO_VERSION from the PyPI wheel"
  tmp=$(mktemp -d)
  trap 'rm -rf "$tmp"' EXIT
  python3 -m pip download -q --no-deps --only-binary=:all: --platform manylinux_2_28_x86_64 \
    --python-version 3.11 --implementation cp "mujoco==$MUJOCO_VERSION" -d "$tmp"
  whl=$(ls "$tmp"/mujoco-*.whl)
  python3 - "$whl" "$tmp" "$MUJOCO_VERSION" <<'PY'
import sys, zipfile
whl, out, ver = sys.argv[1:]
name = f"mujoco/libmujoco.so.{ver}"
with zipfile.ZipFile(whl) as z:
    z.extract(name, out)
PY
  mkdir -p "$LIBDIR"
  mv "$tmp/mujoco/libmujoco.so.$MUJOCO_VERSION" "$LIBDIR/libmujoco.so.$MUJOCO_VERSION.part"
  mv "$LIBDIR/libmujoco.so.$MUJOCO_VERSION.part" "$LIBDIR/libmujoco.so.$MUJOCO_VERSION"
fi
ln -sfn "libmujoco.so.$MUJOCO_VERSION" "$LIBDIR/libmujoco.so"

if [ "${TRELLIS_SKIP_PY:-0}" != 1 ] && ! python3 -c "import c3d" 2>/dev/null; then
  echo "setup: installing the Python 'c3d' reader (PyPI) for the C3D round-trip test"
  python3 -m pip install -q c3d || echo "setup: warning: could not install 'c3d'; that test will be skipped"
fi
if [ "${TRELLIS_SKIP_PY:-0}" != 1 ] && ! python3 -c "import bvh" 2>/dev/null; then
  echo "setup: installing the Python 'bvh' reader (PyPI) for the pose.bvh test"
  python3 -m pip install -q bvh || echo "setup: warning: could not install 'bvh'; that test will fail"
fi
