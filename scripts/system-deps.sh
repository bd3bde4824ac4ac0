#!/usr/bin/env bash
# Install the Debian packages DexPrefs needs when they are missing.
#   system-deps.sh run   headless rendering (EGL through Mesa, OSMesa fallback)
#   system-deps.sh test  the above plus PostgreSQL, Redis and Chromium for the tests
# As root it runs apt-get; otherwise it prints the exact apt-get line and fails.
set -euo pipefail
RENDER="libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6"
TEST="postgresql redis-server chromium fonts-dejavu-core"
case "${1:-run}" in
  run) wanted="$RENDER" ;;
  test) wanted="$RENDER $TEST" ;;
  *) echo "usage: $0 run|test" >&2; exit 2 ;;
esac
missing=()
for pkg in $wanted; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
[ ${#missing[@]} -eq 0 ] && exit 0
line="apt-get install -y --no-install-recommends ${missing[*]}"
if [ "$(id -u)" != 0 ]; then
  echo "missing Debian packages; as root run: apt-get update && $line" >&2
  exit 1
fi
echo "installing Debian packages: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq >/dev/null
$line >/dev/null
