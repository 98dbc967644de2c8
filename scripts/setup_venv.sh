#!/usr/bin/env bash
# Create (or reuse) the pinned Python environment used by the cross-checks, outside the tree.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${COPILOT_VENV:-$HOME/.cache/copilot/venv}"
req=scripts/requirements.txt
stamp="$venv/.copilot-requirements"
if [ -x "$venv/bin/python" ] && [ -f "$stamp" ] && cmp -s "$req" "$stamp"; then
  exit 0
fi
echo "setting up the Python cross-check environment in $venv" >&2
python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check -r "$req"
cp "$req" "$stamp"
