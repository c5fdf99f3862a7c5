#!/bin/sh
# Install autolabel into a Python environment for one image role; both Dockerfiles run this
# (dependencies first, a cached layer; the package after the sources are copied), and
# tests/deploy/test_docker.py runs it with DRY_RUN=1 to check the commands it would run.
#
#   install.sh server    the API's dependencies: docker/requirements-server.txt (no torch)
#   install.sh worker    torch first (from TORCH_INDEX_URL when set, e.g. a CUDA index; else
#                        the CPU wheel in WHEELHOUSE, without its dependencies), then
#                        pyproject's dependencies (torch's own with them), among them
#                        torch==TORCH_VERSION, by then satisfied (a +cpu / +cuXXX local
#                        version matches ==X.Y.Z), so pip fetches no other torch
#   install.sh package   the package itself, --no-deps (its dependencies are in already)
#
# Env (the Dockerfiles pass their build arguments of the same names):
#   PIP_CERT       CA bundle pip trusts, relative to SRC or absolute ("" = pip's own)
#   PIP_INDEX_URL  the package index ("" = pip's default); pip reads it from the environment
#   WHEELHOUSE     worker: folder holding torch-TORCH_VERSION's wheel, relative to SRC or absolute
#   TORCH_VERSION  worker: pyproject's torch pin (required)
#   TORCH_INDEX_URL  worker: an index to take torch from instead of WHEELHOUSE
#   SRC (the repo root), PYTHON (python3), DRY_RUN=1 (print the pip commands, and the worker's
#   requirements as comments; check no file)
# A CA bundle or wheelhouse that is named but missing stops it at once, naming the argument.
set -eu
role=${1:-}
SRC=${SRC:-$(dirname "$0")/..}
PYTHON=${PYTHON:-python3}
PIP="$PYTHON -m pip install --no-cache-dir --disable-pip-version-check --no-input"

run() {
    if [ "${DRY_RUN:-0}" = 1 ]; then echo "$*"; else "$@"; fi
}

fail() {
    echo "install.sh: $*" >&2
    exit 2
}

in_src() {
    case "$1" in
    /*) echo "$1" ;;
    *) echo "$SRC/$1" ;;
    esac
}

check_cert() {
    [ -n "${PIP_CERT:-}" ] || { unset PIP_CERT; return 0; }
    cert=$(in_src "$PIP_CERT")
    if [ "${DRY_RUN:-0}" != 1 ] && [ ! -s "$cert" ]; then
        fail "build argument PIP_CERT: the CA bundle $PIP_CERT is missing from the build context (docker/build-inputs.sh copies this machine's; PIP_CERT= uses pip's own)"
    fi
    PIP_CERT=$cert
    export PIP_CERT
}

[ -n "${PIP_INDEX_URL:-}" ] || unset PIP_INDEX_URL

case "$role" in
server)
    check_cert
    run $PIP -r "$SRC/docker/requirements-server.txt"
    ;;
worker)
    : "${TORCH_VERSION:?TORCH_VERSION must be set (pyproject's torch pin)}"
    check_cert
    if [ -n "${TORCH_INDEX_URL:-}" ]; then
        run $PIP --index-url "$TORCH_INDEX_URL" "torch==$TORCH_VERSION"
    else
        [ -n "${WHEELHOUSE:-}" ] || fail "build argument WHEELHOUSE: empty, and no TORCH_INDEX_URL to take torch from"
        wheels=$(in_src "$WHEELHOUSE")
        if [ "${DRY_RUN:-0}" != 1 ] && ! ls "$wheels"/torch-"$TORCH_VERSION"[+-]*.whl >/dev/null 2>&1; then
            fail "build argument WHEELHOUSE: no torch-$TORCH_VERSION wheel in $WHEELHOUSE (docker/build-inputs.sh copies this machine's; or set TORCH_INDEX_URL)"
        fi
        # the wheel alone; its own dependencies (sympy, networkx, ...) come with the next step
        run $PIP --no-index --no-deps --find-links "$wheels" "torch==$TORCH_VERSION"
    fi
    # pyproject's dependency list, as pip reads it (tomllib: Python >= 3.11)
    deps=$($PYTHON -c 'import sys, tomllib; print("\n".join(tomllib.load(open(sys.argv[1], "rb"))["project"]["dependencies"]))' "$SRC/pyproject.toml")
    reqs=$(mktemp)
    printf '%s\n' "$deps" >"$reqs"
    run $PIP -r "$reqs"
    [ "${DRY_RUN:-0}" != 1 ] || sed 's/^/# /' "$reqs"
    rm -f "$reqs"
    run $PYTHON -m pip check
    ;;
package)
    run $PIP --no-deps "$SRC"
    ;;
*)
    echo "usage: $0 server|worker|package" >&2
    exit 2
    ;;
esac
