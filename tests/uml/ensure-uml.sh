#!/bin/bash
# ensure-uml.sh: make sure this machine can run tests/uml/run-in-uml.sh.
#
# Needs Debian's user-mode-linux (linux.uml: a Linux kernel with the in-kernel CAN stack that
# runs as an ordinary process) and kmod (insmod/modprobe, used inside the guest to load can,
# can-raw, vcan and overlay). Installs whatever is missing with apt-get, quietly; a second run
# is a no-op. Exits non-zero, with the reason on stderr, if the tools cannot be provided, so
# that CI fails here instead of the SocketCAN tests being skipped later.
set -euo pipefail

export PATH="/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin:$PATH"
missing=()
command -v linux.uml >/dev/null 2>&1 || missing+=(user-mode-linux)
command -v insmod >/dev/null 2>&1 && command -v modprobe >/dev/null 2>&1 || missing+=(kmod)
[ ${#missing[@]} -eq 0 ] && exit 0

fail() { echo "ensure-uml: $*" >&2; exit 1; }
echo "ensure-uml: installing ${missing[*]}" >&2
command -v apt-get >/dev/null 2>&1 || fail "apt-get not found; install ${missing[*]} by hand"
SUDO=()
if [ "$(id -u)" != 0 ]; then
  command -v sudo >/dev/null 2>&1 || fail "not root and no sudo; run: apt-get install ${missing[*]}"
  SUDO=(sudo -n)
fi
log=$(mktemp)
trap 'rm -f "$log"' EXIT
export DEBIAN_FRONTEND=noninteractive
"${SUDO[@]}" apt-get update -qq >"$log" 2>&1 ||
  { cat "$log" >&2; fail "apt-get update failed"; }
"${SUDO[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" >"$log" 2>&1 ||
  { cat "$log" >&2; fail "apt-get install ${missing[*]} failed"; }
command -v linux.uml >/dev/null 2>&1 || fail "linux.uml still missing after install"
command -v insmod >/dev/null 2>&1 || fail "insmod still missing after install"
ls -d /usr/lib/uml/modules/*/kernel/net/can >/dev/null 2>&1 ||
  fail "no CAN modules under /usr/lib/uml/modules"
echo "ensure-uml: ok" >&2
