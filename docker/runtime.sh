#!/bin/sh
# The runtime both images share (their first stage): Python >= 3.11 (the base image's, or
# Debian's python3 from its apt sources when it has none) and the user `autolabel` (uid 10001)
# that owns /data, the one directory the service writes besides /tmp.
set -eu
if ! command -v python3 >/dev/null 2>&1; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends python3 python3-venv >/dev/null
    apt-get clean
    rm -rf /var/lib/apt/lists/* /var/log/apt /var/log/dpkg.log
fi
python3 -c 'import sys; assert sys.version_info >= (3, 11), f"Python >= 3.11 needed, the base image has {sys.version}"'
useradd --system --uid 10001 --home-dir /home/autolabel --create-home --shell /usr/sbin/nologin autolabel
mkdir -p /data
chown autolabel:autolabel /data
