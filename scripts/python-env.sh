#!/usr/bin/env bash
# Creates (once) the Python virtual environment of the examples and prints the
# path of its interpreter. Idempotent and safe to call from parallel tests.
#   PRIOSTACK_PY_VENV  where to put it (default: <repo>/target/py-venv)
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
venv="${PRIOSTACK_PY_VENV:-$repo/target/py-venv}"
req="$repo/examples/requirements.txt"
mkdir -p "$(dirname "$venv")"
exec 9>"$venv.lock"
flock 9
stamp="$venv/.requirements"
if [[ ! -x "$venv/bin/python" ]] || ! cmp -s "$req" "$stamp"; then
    python3 -m venv "$venv" >&2
    "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$req" >&2
    cp "$req" "$stamp"
fi
echo "$venv/bin/python"
