#!/usr/bin/env bash
# Build and install the Python package from this checkout into a venv of its own
# (python/.venv, or $UNISPH_VENV), then run its pytest suite; arguments go to pytest.
# "No tests ran" (pytest exit 5) is a failure.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
venv=${UNISPH_VENV:-$here/.venv}
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
# pip builds the wheel with maturin (release, abi3) from ../crates/unisph-py.
"$venv/bin/pip" install --quiet --disable-pip-version-check "$here[test]"
# From outside python/, so that `import unisph` is the installed package, not the source folder.
cd "$here/.."
status=0
"$venv/bin/python" -I -m pytest "$here/tests" -q -p no:cacheprovider "$@" || status=$?
if [ "$status" -eq 5 ]; then
    echo "python/test.sh: no test ran" >&2
    exit 1
fi
exit "$status"
