#!/usr/bin/env bash
# Creates target/py-venv with the pinned interop requirements. Idempotent:
# re-running only reinstalls when requirements.txt changed.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
venv="${CHAINRIG_PY_VENV:-$root/target/py-venv}"
req="$root/scripts/py/requirements.txt"
stamp="$venv/.requirements.txt"
command -v python3 >/dev/null || { echo "venv.sh: python3 not found" >&2; exit 1; }
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
if ! cmp -s "$req" "$stamp"; then
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req"
    cp "$req" "$stamp"
fi
echo "$venv/bin/python"
