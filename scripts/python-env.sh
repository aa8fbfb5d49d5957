#!/usr/bin/env bash
# Creates (once) a Python virtual environment and prints the path of its
# interpreter. Idempotent and safe to call from parallel tests.
#   scripts/python-env.sh              the examples' clients (examples/requirements.txt)
#   scripts/python-env.sh REQUIREMENTS another set, in a venv of its own named after
#                                      the requirements' folder (tests/urdf/requirements.txt:
#                                      pinocchio for the URDF cross-check)
#   PRIOSTACK_PY_VENV  where to put the examples' venv (default: <repo>/target/py-venv);
#                      other sets go next to it, suffixed with their folder's name
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
venv="${PRIOSTACK_PY_VENV:-$repo/target/py-venv}"
req="$repo/examples/requirements.txt"
if [[ $# -ge 1 ]]; then
    req="$(cd "$(dirname "$1")" && pwd)/$(basename "$1")"
    venv="$venv-$(basename "$(dirname "$req")")"
fi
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
