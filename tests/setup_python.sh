#!/usr/bin/env bash
# Creates <repo>/.venv with Python 3.11 and installs tests/requirements.txt.
# Idempotent: a stamp file holding the hash of requirements.txt makes a second
# run a fast no-op. Used by tests/run_importer_tests.sh and the benchmarks.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/.." && pwd)"
venv="$root/.venv"
req="$here/requirements.txt"
stamp="$venv/.uvms-zmp-requirements.sha256"
want="$(sha256sum "$req" | cut -d' ' -f1)"

if [[ -x "$venv/bin/python" && -f "$stamp" && "$(cat "$stamp")" == "$want" ]] \
   && "$venv/bin/python" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
    exit 0
fi

py=""
for cand in python3.11 python3; do
    if command -v "$cand" >/dev/null 2>&1 \
       && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
        py="$cand"; break
    fi
done
if [[ -z "$py" ]]; then
    echo "setup_python.sh: Python 3.11 not found (tried python3.11, python3)" >&2
    exit 1
fi

echo "setup_python.sh: creating $venv with $("$py" --version)" >&2
rm -rf "$venv"
"$py" -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade pip >&2
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req" >&2
echo "$want" > "$stamp"
