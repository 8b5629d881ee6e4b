#!/usr/bin/env bash
# The whole test suite from a fresh machine: system packages, the .venv, services, lint, types, tests.
# Extra arguments go to pytest (e.g. `bash tests/run.sh tests/study -x`).
# THROWLAB_PYTHON (default python3) is the Python, THROWLAB_VENV (default .venv) its environment:
# .ci/run's second leg runs `THROWLAB_PYTHON=python3.13 THROWLAB_VENV=.venv-3.13 bash tests/run.sh …`.
set -euo pipefail
cd "$(dirname "$0")/.."
# runuser and pg_ctlcluster live in the sbin folders, which a minimal PATH lacks
export PATH="$PATH:/usr/sbin:/sbin"

as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }

python=${THROWLAB_PYTHON:-python3}
venv=${THROWLAB_VENV:-.venv}
command -v "$python" >/dev/null || { echo "no $python on PATH" >&2; exit 1; }
# Python 3.11.2 (Debian 12's) to 3.13 (pyproject.toml's requires-python)
"$python" -c 'import sys; sys.exit(not ((3, 11, 2) <= sys.version_info[:3] < (3, 14)))' || {
  echo "ThrowLab needs Python 3.11.2 to 3.13; $python is $("$python" -V 2>&1)" >&2; exit 1; }
pyver=$("$python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')

# System packages: Debian's Chromium drives the browser tests (Playwright cannot download a browser
# here); PostgreSQL is the second database every database test also runs against; npm installs
# axe-core, which the accessibility test injects into every page.
missing=()
[ -x /usr/bin/chromium ] || missing+=(chromium)
command -v pg_ctlcluster >/dev/null || missing+=(postgresql)
command -v npm >/dev/null || missing+=(npm)
# Debian's own Python makes environments only with its venv package; PyPI's pybullet has wheels
# for 3.11 only, so on any other Python pip compiles it: g++ and the Python headers (7-10 min).
debian_python=false
case "$(readlink -f "$(command -v "$python")")" in /usr/bin/*) debian_python=true ;; esac
if $debian_python && ! dpkg -s "python${pyver}-venv" >/dev/null 2>&1; then
  missing+=("python${pyver}-venv")
fi
if [ "$pyver" != 3.11 ]; then
  command -v g++ >/dev/null || missing+=(g++)
  "$python" -c 'import os, sys, sysconfig
sys.exit(not os.path.exists(os.path.join(sysconfig.get_path("include"), "Python.h")))' \
    || { $debian_python && missing+=("python${pyver}-dev"); } \
    || { echo "$python has no C headers (Python.h): pybullet cannot be compiled" >&2; exit 1; }
fi
if [ ${#missing[@]} -gt 0 ]; then
  echo "== installing system packages: ${missing[*]}"
  as_root env DEBIAN_FRONTEND=noninteractive apt-get update -qq
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

[ -x "$venv/bin/python" ] || "$python" -m venv "$venv"
"$venv/bin/python" -m pip install -q --disable-pip-version-check -e '.[test]'
# The browser tests' JavaScript (axe-core), exactly as the lock file pins it.
npm ci --prefix tests/browser/axe --no-audit --no-fund --silent

# PostgreSQL: start the machine's cluster and make a throwaway test database.
if command -v pg_lsclusters >/dev/null; then
  read -r pg_version pg_cluster _ < <(pg_lsclusters --no-header | head -n 1)
  as_root pg_ctlcluster "$pg_version" "$pg_cluster" start 2>/dev/null || true
  pg_port=$(pg_lsclusters --no-header | awk 'NR==1 {print $3}')
  as_root runuser -u postgres -- psql -q -p "$pg_port" -v ON_ERROR_STOP=1 <<SQL >/dev/null
DO \$\$ BEGIN
  IF NOT EXISTS (SELECT FROM pg_roles WHERE rolname = 'throwlab') THEN
    CREATE ROLE throwlab LOGIN PASSWORD 'throwlab' CREATEDB;
  END IF;
END \$\$;
-- DROP DATABASE ... WITH (FORCE) of a test database must end an autovacuum worker that happens to
-- be in it, which PostgreSQL 15 allows only to members of pg_signal_backend (without it one
-- teardown in leg 2 failed: "must be a member of the role whose process is being terminated")
GRANT pg_signal_backend TO throwlab;
SQL
  export THROWLAB_TEST_POSTGRES_URL="postgresql+psycopg://throwlab:throwlab@127.0.0.1:${pg_port}/postgres"
fi

echo "== ruff"
"$venv/bin/ruff" check .
echo "== mypy"
"$venv/bin/mypy"
echo "== pytest ($("$venv/bin/python" -V))"
exec "$venv/bin/pytest" "$@"
