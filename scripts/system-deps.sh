#!/usr/bin/env bash
# System libraries that pip cannot install. open3d (point clouds, thesis chapters 5-6)
# needs libusb-1.0 at import time. Installed with apt-get when running as root;
# otherwise we say exactly what to run. Set NEGOBS_SKIP_SYSTEM_DEPS=1 to skip this check.
set -euo pipefail
[ "${NEGOBS_SKIP_SYSTEM_DEPS:-0}" = "1" ] && exit 0
if ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  exit 0
fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
  echo "installing libusb-1.0-0 (needed by open3d) with apt-get"
  DEBIAN_FRONTEND=noninteractive apt-get update -qq >/dev/null
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
  exit 0
fi
cat >&2 <<'MSG'
error: open3d needs the system library libusb-1.0, which is not installed.
  Debian/Ubuntu:  sudo apt-get install -y libusb-1.0-0
  Fedora:         sudo dnf install libusb1
  macOS:          brew install libusb
Then run make again (or set NEGOBS_SKIP_SYSTEM_DEPS=1 to go on without the geometry stage).
MSG
exit 1
