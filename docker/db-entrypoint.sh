#!/bin/sh
# The database image's entrypoint (docker/Dockerfile.db), as the upstream postgres image reads
# its settings: on the first start (no PG_VERSION in PGDATA) make the cluster with superuser
# POSTGRES_USER, whose password is POSTGRES_PASSWORD_FILE's content (or POSTGRES_PASSWORD),
# the database POSTGRES_DB with the postgis extension, password (scram) logins over TCP and
# trust on the container's own unix socket; then run the command (postgres, on all addresses).
set -eu
POSTGRES_USER=${POSTGRES_USER:-postgres}
POSTGRES_DB=${POSTGRES_DB:-$POSTGRES_USER}

if [ "${1:-}" = postgres ] && [ ! -s "$PGDATA/PG_VERSION" ]; then
    pwfile=$(mktemp)
    trap 'rm -f "$pwfile"' EXIT
    if [ -n "${POSTGRES_PASSWORD_FILE:-}" ]; then
        [ -r "$POSTGRES_PASSWORD_FILE" ] || { echo "db-entrypoint: POSTGRES_PASSWORD_FILE=$POSTGRES_PASSWORD_FILE is not readable by $(id -un)" >&2; exit 2; }
        head -n 1 "$POSTGRES_PASSWORD_FILE" >"$pwfile"
    elif [ -n "${POSTGRES_PASSWORD:-}" ]; then
        printf '%s\n' "$POSTGRES_PASSWORD" >"$pwfile"
    else
        echo "db-entrypoint: set POSTGRES_PASSWORD_FILE (or POSTGRES_PASSWORD): no database without a password" >&2
        exit 2
    fi
    [ -s "$pwfile" ] || { echo "db-entrypoint: the password is empty" >&2; exit 2; }
    initdb -D "$PGDATA" -U "$POSTGRES_USER" --pwfile="$pwfile" -E UTF8 --locale=C.UTF-8 \
        --auth-local=trust --auth-host=scram-sha-256 >/dev/null
    rm -f "$pwfile"
    echo "host all all all scram-sha-256" >>"$PGDATA/pg_hba.conf"
    echo "listen_addresses = '*'" >>"$PGDATA/postgresql.conf"
    # set up on a socket pg_isready (the healthcheck) does not watch, reachable by nobody else
    setup=$(mktemp -d)
    pg_ctl -D "$PGDATA" -o "-c listen_addresses='' -c unix_socket_directories=$setup" -w -s start
    if [ "$POSTGRES_DB" != postgres ]; then
        psql -v ON_ERROR_STOP=1 -q -h "$setup" -U "$POSTGRES_USER" -d postgres \
            -c "CREATE DATABASE \"$POSTGRES_DB\""
    fi
    psql -v ON_ERROR_STOP=1 -q -h "$setup" -U "$POSTGRES_USER" -d "$POSTGRES_DB" \
        -c "CREATE EXTENSION IF NOT EXISTS postgis"
    pg_ctl -D "$PGDATA" -m fast -w -s stop
    rmdir "$setup" 2>/dev/null || true
    echo "db-entrypoint: database $POSTGRES_DB made for $POSTGRES_USER"
fi
exec "$@"
