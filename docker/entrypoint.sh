#!/bin/sh
# Container entrypoint: secrets come from files (Docker secrets), never from the image or the
# container's configuration, so `docker inspect` shows only their paths. For each NAME below,
# NAME_FILE names a file whose content becomes NAME in the command's environment:
#   PGPASSWORD         libpq's password (psycopg, so SQLAlchemy and Procrastinate too): the
#                      database URL carries none
#   AUTOLABEL_TOKENS   the API tokens, JSON {"<token>": ["submit", ...]}
set -eu
for name in PGPASSWORD AUTOLABEL_TOKENS; do
    eval "file=\${${name}_FILE:-}"
    if [ -n "$file" ]; then
        [ -r "$file" ] || { echo "entrypoint: ${name}_FILE=$file is not readable" >&2; exit 2; }
        value=$(cat "$file")
        export "$name=$value"
    fi
done
exec "$@"
