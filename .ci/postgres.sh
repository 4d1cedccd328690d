#!/usr/bin/env bash
# A local PostgreSQL server with a test database for the distributed-tuning test (tests/test_tuning_workers.py).
#
# Runs as root on Debian 12; idempotent (installs, creates and starts only what is missing) and prints nothing
# but errors. Afterwards the test database is reachable as
#   postgresql+psycopg2://sb3draco:sb3draco@localhost:5432/sb3draco_test
# (role, password, database and port can be changed with SB3_DRACO_PG_USER, SB3_DRACO_PG_PASSWORD,
# SB3_DRACO_PG_DB and SB3_DRACO_PG_PORT); export it as SB3_DRACO_TEST_POSTGRES_URL for the test.
set -euo pipefail

PG_USER="${SB3_DRACO_PG_USER:-sb3draco}"
PG_PASSWORD="${SB3_DRACO_PG_PASSWORD:-sb3draco}"
PG_DB="${SB3_DRACO_PG_DB:-sb3draco_test}"
PG_PORT="${SB3_DRACO_PG_PORT:-5432}"

if [ "$(id -u)" -ne 0 ]; then
    echo "postgres.sh: must run as root (it installs and starts the server)" >&2
    exit 1
fi

# 1. The server package, only if no server version is installed.
if ! compgen -G "/usr/lib/postgresql/*/bin/postgres" >/dev/null; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null
    apt-get install -y -qq postgresql >/dev/null
fi
PG_VERSION="$(find /usr/lib/postgresql -mindepth 1 -maxdepth 1 -printf '%f\n' | sort -V | tail -n 1)"

# 2. A cluster on the port (the package creates "main"; a container image may come without one).
if ! pg_lsclusters -h | awk -v v="$PG_VERSION" '$1 == v && $2 == "main" {found = 1} END {exit !found}'; then
    pg_createcluster --port "$PG_PORT" "$PG_VERSION" main >/dev/null
fi

# 3. Started (status exits 0 when running, 3 when down).
if ! pg_ctlcluster "$PG_VERSION" main status >/dev/null 2>&1; then
    pg_ctlcluster "$PG_VERSION" main start >/dev/null
fi
CLUSTER_PORT="$(pg_lsclusters -h | awk -v v="$PG_VERSION" '$1 == v && $2 == "main" {print $3}')"
if [ "$CLUSTER_PORT" != "$PG_PORT" ]; then
    echo "postgres.sh: cluster $PG_VERSION/main listens on port $CLUSTER_PORT, not $PG_PORT" >&2
    exit 1
fi
for _ in $(seq 1 60); do
    pg_isready -q -h localhost -p "$PG_PORT" && break
    sleep 0.5
done
if ! pg_isready -q -h localhost -p "$PG_PORT"; then
    echo "postgres.sh: the server on localhost:$PG_PORT is not accepting connections" >&2
    exit 1
fi

# 4. Role and database (password login over TCP on localhost: Debian's pg_hba.conf uses scram-sha-256 there).
psql_admin() {
    runuser -u postgres -- psql -p "$PG_PORT" -v ON_ERROR_STOP=1 -qtAX "$@"
}
if [ "$(psql_admin -c "SELECT 1 FROM pg_roles WHERE rolname = '$PG_USER'")" != "1" ]; then
    psql_admin -c "CREATE ROLE \"$PG_USER\" LOGIN PASSWORD '$PG_PASSWORD'" >/dev/null
else
    psql_admin -c "ALTER ROLE \"$PG_USER\" LOGIN PASSWORD '$PG_PASSWORD'" >/dev/null
fi
if [ "$(psql_admin -c "SELECT 1 FROM pg_database WHERE datname = '$PG_DB'")" != "1" ]; then
    psql_admin -c "CREATE DATABASE \"$PG_DB\" OWNER \"$PG_USER\"" >/dev/null
fi
