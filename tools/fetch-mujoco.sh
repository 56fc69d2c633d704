#!/usr/bin/env bash
# Fetches MuJoCo 3.17.0's shared library from the pinned PyPI wheel into vendor/mujoco/lib,
# verifying both the wheel and the library by sha256. Idempotent: does nothing when the
# verified library is already in place. mujoco-rs links against this folder (see
# .cargo/config.toml) and build.rs adds it to the binaries' rpath.
set -euo pipefail

VERSION=3.17.0
WHEEL=mujoco-3.17.0-cp311-cp311-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl
WHEEL_SHA256=d66928d86a2d1b601bbaa4dc11db50214d17d5301bb8afd84721313b67ff0874
SO_SHA256=23496b023ee80fb61ab71167e94bc649f9941710fde96b18bb8204fb332523ad

root=$(cd "$(dirname "$0")/.." && pwd)
lib_dir="$root/vendor/mujoco/lib"
so="$lib_dir/libmujoco.so.$VERSION"

verify() { # file expected-sha256
  [ -f "$1" ] && [ "$(sha256sum "$1" | cut -d' ' -f1)" = "$2" ]
}

if verify "$so" "$SO_SHA256" && [ -L "$lib_dir/libmujoco.so" ]; then
  exit 0
fi

if [ "$(uname -s)-$(uname -m)" != "Linux-x86_64" ]; then
  echo "fetch-mujoco: only Linux x86_64 is supported (the pinned wheel is manylinux x86_64)" >&2
  exit 1
fi

download="$root/vendor/download"
mkdir -p "$download" "$lib_dir"
if ! verify "$download/$WHEEL" "$WHEEL_SHA256"; then
  echo "fetch-mujoco: downloading mujoco==$VERSION from PyPI" >&2
  rm -f "$download/$WHEEL"
  python3 -m pip download --quiet --no-deps --only-binary=:all: \
    --python-version 3.11 --platform manylinux_2_28_x86_64 \
    --dest "$download" "mujoco==$VERSION"
fi
if ! verify "$download/$WHEEL" "$WHEEL_SHA256"; then
  echo "fetch-mujoco: $download/$WHEEL is missing or its sha256 is not $WHEEL_SHA256" >&2
  exit 1
fi

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
unzip -q -o "$download/$WHEEL" "mujoco/libmujoco.so.$VERSION" -d "$tmp"
if ! verify "$tmp/mujoco/libmujoco.so.$VERSION" "$SO_SHA256"; then
  echo "fetch-mujoco: libmujoco.so.$VERSION in the wheel has an unexpected sha256" >&2
  exit 1
fi
mv "$tmp/mujoco/libmujoco.so.$VERSION" "$so"
ln -sf "libmujoco.so.$VERSION" "$lib_dir/libmujoco.so"
echo "fetch-mujoco: MuJoCo $VERSION ready in $lib_dir" >&2
