#!/usr/bin/env bash
# fetch.sh - make sure everything the vcan guest needs is on this machine.
#
#   tests/vcan/fetch.sh [CACHE_DIR]        (default CACHE_DIR: <checkout>/.ci/cache/vcan)
#
# 1. qemu-system-x86_64: apt-installed (as root, `apt-get update` first) when missing.
# 2. Debian's stock kernel (the package behind linux-image-amd64, resolved with
#    `apt-cache depends`), busybox-static and can-utils (candump, cansend, cangen for the C
#    ECU's test in the guest; linked against libc only, so they run from the unpack in the
#    guest's chroot into the host root): downloaded with `apt-get download` and unpacked
#    with `dpkg -x` into CACHE_DIR, never installed on the host.
#
# Idempotent: a finished unpack leaves a stamp file and is not repeated; a half-finished one is
# redone. Everything lands inside CACHE_DIR (in the checkout's .ci/cache/, which git ignores).
# On the last line it prints the variables run_guest.sh needs:
#   VCAN_KERNEL_PKG=...  VCAN_KERNEL_DIR=...  VCAN_BUSYBOX=...  VCAN_CAN_UTILS=...(bin folder)
# Anything missing or failing ends with a non-zero exit and one line "vcan-fetch: MISSING: ...".
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
cache=${1:-$repo/.ci/cache/vcan}
mkdir -p "$cache"
cache=$(cd "$cache" && pwd)

die() { echo "vcan-fetch: MISSING: $*" >&2; exit 1; }
log() { echo "vcan-fetch: $*" >&2; }

apt_updated=0
apt_update_once() {
    # apt-cache and apt-get download need fresh package lists; do it once per run, and only
    # when a look-up or download actually needs it.
    if [ "$apt_updated" = 0 ]; then
        log "apt-get update"
        apt-get update -q >"$cache/apt-update.log" 2>&1 \
            || die "apt-get update failed (see $cache/apt-update.log)"
        apt_updated=1
    fi
}

# --- 1. qemu --------------------------------------------------------------------------------
if ! command -v qemu-system-x86_64 >/dev/null 2>&1; then
    [ "$(id -u)" = 0 ] || die "qemu-system-x86_64 (package qemu-system-x86); not root, cannot apt-get install it"
    apt_update_once
    log "apt-get install qemu-system-x86"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends qemu-system-x86 \
        >"$cache/apt-install-qemu.log" 2>&1 \
        || die "qemu-system-x86: apt-get install failed (see $cache/apt-install-qemu.log)"
    command -v qemu-system-x86_64 >/dev/null 2>&1 \
        || die "qemu-system-x86_64 not found after installing qemu-system-x86"
fi

# --- 2. the packages unpacked into the cache -----------------------------------------------
# The kernel package's name changes with each Debian kernel ABI bump, so it is looked up, but a
# cached unpack is reused as long as it is complete (the stamp file names the package).
kernel_pkg=""
if [ -f "$cache/kernel.pkg" ]; then
    kernel_pkg=$(cat "$cache/kernel.pkg")
fi
if [ -z "$kernel_pkg" ] || [ ! -f "$cache/$kernel_pkg/.unpacked" ]; then
    apt_update_once
    kernel_pkg=$(apt-cache depends linux-image-amd64 2>/dev/null \
                 | awk '/Depends: linux-image-[0-9]/{print $2; exit}')
    [ -n "$kernel_pkg" ] || die "kernel package: 'apt-cache depends linux-image-amd64' names no linux-image-<version> package"
fi

# fetch_unpack PKG: apt-get download PKG into $cache/debs, dpkg -x into $cache/PKG.
fetch_unpack() {
    local pkg=$1 dest="$cache/$1"
    if [ -f "$dest/.unpacked" ]; then
        return 0
    fi
    apt_update_once
    mkdir -p "$cache/debs"
    local deb
    deb=$(ls "$cache/debs/${pkg}_"*.deb 2>/dev/null | head -n1 || true)
    if [ -z "$deb" ]; then
        log "apt-get download $pkg"
        (cd "$cache/debs" && apt-get download -q "$pkg" >"$cache/download-$pkg.log" 2>&1) \
            || die "$pkg: apt-get download failed (see $cache/download-$pkg.log)"
        deb=$(ls "$cache/debs/${pkg}_"*.deb 2>/dev/null | head -n1 || true)
        [ -n "$deb" ] || die "$pkg: apt-get download left no .deb in $cache/debs"
    fi
    log "dpkg -x $(basename "$deb")"
    rm -rf "$dest" "$dest.tmp"
    dpkg -x "$deb" "$dest.tmp" || die "$pkg: dpkg -x $deb failed"
    mv "$dest.tmp" "$dest"
    touch "$dest/.unpacked"
}

fetch_unpack "$kernel_pkg"
echo "$kernel_pkg" >"$cache/kernel.pkg"
fetch_unpack busybox-static
fetch_unpack can-utils

kdir="$cache/$kernel_pkg"
vmlinuz=$(ls "$kdir"/boot/vmlinuz-* 2>/dev/null | head -n1 || true)
[ -n "$vmlinuz" ] || die "$kernel_pkg: no boot/vmlinuz-* in the unpacked package"
busybox="$cache/busybox-static/bin/busybox"
[ -x "$busybox" ] || die "busybox-static: no executable bin/busybox in the unpacked package"
canutils="$cache/can-utils/usr/bin"
for tool in candump cansend cangen; do
    [ -x "$canutils/$tool" ] || die "can-utils: no executable usr/bin/$tool in the unpacked package"
done

echo "VCAN_KERNEL_PKG=$kernel_pkg VCAN_KERNEL_DIR=$kdir VCAN_BUSYBOX=$busybox VCAN_CAN_UTILS=$canutils"
