#!/bin/sh
# Make the base image the images build on where Docker Hub cannot be reached: Debian bookworm
# (minbase) from the apt mirror this machine already uses, imported as BASE_TAG.
#   docker/base-image.sh            # builds autolabel-base:bookworm if it is missing
#   FORCE=1 docker/base-image.sh    # builds it again
# Env: BASE_TAG (autolabel-base:bookworm), MIRROR (default: the first URIs of
# /etc/apt/sources.list.d/debian.sources, else the deb line of /etc/apt/sources.list).
# Needs root and debootstrap (apt-get install debootstrap).
set -eu
BASE_TAG=${BASE_TAG:-autolabel-base:bookworm}

if [ "${FORCE:-0}" != 1 ] && docker image inspect "$BASE_TAG" >/dev/null 2>&1; then
    echo "base image $BASE_TAG present"
    exit 0
fi
command -v debootstrap >/dev/null || { echo "debootstrap is missing (apt-get install debootstrap)" >&2; exit 1; }

host_mirror() {
    if [ -f /etc/apt/sources.list.d/debian.sources ]; then
        awk '/^URIs:/ {print $2; exit}' /etc/apt/sources.list.d/debian.sources
    elif [ -f /etc/apt/sources.list ]; then
        awk '$1 == "deb" {for (i = 2; i <= NF; i++) if ($i ~ /^[a-z]+:\/\//) {print $i; exit}}' /etc/apt/sources.list
    fi
}
MIRROR=${MIRROR:-$(host_mirror)}
[ -n "$MIRROR" ] || { echo "no apt mirror found on this machine: set MIRROR" >&2; exit 1; }
SECURITY=${SECURITY:-$(echo "$MIRROR" | sed 's#/debian/*$#/debian-security#')}

ROOTFS=$(mktemp -d /var/tmp/autolabel-base.XXXXXX)
cleanup() {
    # debootstrap mounts proc and sys inside; never delete through a mount
    for m in proc sys; do umount "$ROOTFS/$m" 2>/dev/null || true; done
    rm -rf --one-file-system "$ROOTFS"
}
trap cleanup EXIT
echo "debootstrap bookworm from $MIRROR into $ROOTFS"
debootstrap --variant=minbase bookworm "$ROOTFS" "$MIRROR" >"$ROOTFS.log" 2>&1 || {
    tail -20 "$ROOTFS.log" >&2
    rm -f "$ROOTFS.log"
    exit 1
}
rm -f "$ROOTFS.log"
cat >"$ROOTFS/etc/apt/sources.list" <<EOF
deb $MIRROR bookworm main
deb $MIRROR bookworm-updates main
deb $SECURITY bookworm-security main
EOF
# what an image build would otherwise carry along: package caches and lists, logs
rm -rf "$ROOTFS"/var/cache/apt/archives/*.deb "$ROOTFS"/var/lib/apt/lists/* "$ROOTFS"/var/log/*.log
tar -C "$ROOTFS" --one-file-system -c . | docker import \
    --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'CMD ["/bin/bash"]' \
    - "$BASE_TAG"
docker image ls "$BASE_TAG"
