#!/bin/sh
# Put this machine's build inputs where the Dockerfiles read them (docker/build-inputs/, git-
# and never image-tracked: only the build stages see it):
#   ca-certificates.crt   the CA bundle pip trusts here (build argument PIP_CERT): PIP_CERT from
#                         the environment, else pip's `cert` setting, else the system bundle
#   wheels/               torch's CPU wheel (build argument WHEELHOUSE), fetched by this
#                         machine's pip and its own settings (its local indexes and find-links)
# Prints the pip index this machine uses ("" = PyPI), the value for the PIP_INDEX_URL argument.
# Env: PYTHON (a Python with pip; python3), TORCH_VERSION (pyproject's pin).
set -eu
HERE=$(cd "$(dirname "$0")" && pwd)
OUT=$HERE/build-inputs
PYTHON=${PYTHON:-python3}
TORCH_VERSION=${TORCH_VERSION:-$(sed -n 's/^ *"torch==\([^"]*\)".*/\1/p' "$HERE/../pyproject.toml")}
[ -n "$TORCH_VERSION" ] || { echo "build-inputs.sh: no torch pin in pyproject.toml" >&2; exit 1; }
mkdir -p "$OUT/wheels"

cert=${PIP_CERT:-$($PYTHON -m pip config get global.cert 2>/dev/null || true)}
cert=${cert:-/etc/ssl/certs/ca-certificates.crt}
[ -s "$cert" ] || { echo "build-inputs.sh: no CA bundle at $cert (set PIP_CERT)" >&2; exit 1; }
cmp -s "$cert" "$OUT/ca-certificates.crt" 2>/dev/null || cp "$cert" "$OUT/ca-certificates.crt"

if ! ls "$OUT/wheels"/torch-"$TORCH_VERSION"[+-]*cp311*.whl >/dev/null 2>&1; then
    # the images' Python is 3.11 (Debian bookworm's, or python:3.11-slim)
    $PYTHON -m pip download --quiet --no-deps --only-binary=:all: --python-version 3.11 \
        --platform manylinux_2_28_x86_64 -d "$OUT/wheels" "torch==$TORCH_VERSION" >&2
fi
ls "$OUT/wheels"/torch-"$TORCH_VERSION"[+-]*.whl >/dev/null

index=${PIP_INDEX_URL:-$($PYTHON -m pip config get global.index-url 2>/dev/null || true)}
echo "$index"
