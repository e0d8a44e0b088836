#!/usr/bin/env bash
# Install EngineBench with its test extras and run the whole suite: lint, types, tests.
# Installs the system packages the browser and compose tests need (Debian chromium,
# docker-compose, postgresql) and the JavaScript formatter's Node.js (Debian npm) when they are
# missing; everything else comes from PyPI and the npm registry.
set -euo pipefail
cd "$(dirname "$0")/.."

need=()
command -v chromium >/dev/null 2>&1 || need+=(chromium)
command -v docker-compose >/dev/null 2>&1 || need+=(docker-compose)
command -v npm >/dev/null 2>&1 || need+=(npm)
if [ ${#need[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi

# The server tests run on SQLite and on PostgreSQL. Without a PostgreSQL on 127.0.0.1:5432 (or the
# ENGINEBENCH_TEST_POSTGRES_URL given), install Debian's postgresql and start a throwaway cluster that
# this script owns (own port and directory, trust for 127.0.0.1) and drops on exit.
if [ -z "${ENGINEBENCH_TEST_POSTGRES_URL:-}" ] && { [ "${ENGINEBENCH_TEST_OWN_POSTGRES:-0}" = 1 ] || \
     ! { command -v pg_isready >/dev/null 2>&1 && pg_isready -q -h 127.0.0.1 -p 5432; }; }; then
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  if ! command -v pg_createcluster >/dev/null 2>&1; then
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq postgresql >/dev/null
  fi
  pg_version=$(ls /usr/lib/postgresql | sort -V | tail -1)
  pg_port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
  pg_name="enginebench-test-$$"
  pg_dir=$(mktemp -d /tmp/enginebench-pg.XXXXXX)
  $SUDO chown postgres: "$pg_dir"
  trap '$SUDO pg_dropcluster --stop "$pg_version" "$pg_name" >/dev/null 2>&1 || true; $SUDO rm -rf "$pg_dir"' EXIT
  $SUDO pg_createcluster -q -d "$pg_dir/data" -p "$pg_port" "$pg_version" "$pg_name" -- \
    --auth-local=trust --auth-host=trust >/dev/null
  $SUDO pg_ctlcluster "$pg_version" "$pg_name" start
  export ENGINEBENCH_TEST_POSTGRES_URL="postgresql+psycopg://postgres@127.0.0.1:$pg_port/postgres"
  echo "PostgreSQL $pg_version for the tests: throwaway cluster $pg_name on 127.0.0.1:$pg_port"
fi

python3 -m venv .venv
. .venv/bin/activate
python -m pip install -q --upgrade pip
python -m pip install -q -e ".[test]"

ruff check .
ruff format --check .
npm ci --prefix scripts/js --no-audit --no-fund --silent
scripts/js/node_modules/.bin/prettier --config scripts/js/.prettierrc.json --check "web/js/**/*.js"
python -m mypy engine_core server
# two test processes (ENGINEBENCH_TEST_WORKERS; 0 = one, in this process), each taking whole files
python -m pytest -n "${ENGINEBENCH_TEST_WORKERS:-2}" --dist loadfile "$@"
