#!/usr/bin/env bash
# The Python host's check: install the package (and pytest) into a fresh venv, then run
# its tests against the QEMU firmware. REQUIRE_QEMU=1 makes a missing QEMU or firmware
# a failure instead of a skip. RCM_FIRMWARE_ELF names a prebuilt ELF (else the tests
# build it with cargo). PYTHON picks the interpreter (default python3); VENV the venv's
# directory (default: a temporary one, removed afterwards).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
python="${PYTHON:-python3}"
# Paths given relative to the caller's directory stay right after the `cd` below.
for var in RCM_FIRMWARE_ELF RCM_HOST_SIM; do
    if [[ -n "${!var:-}" && "${!var}" != /* ]]; then export "$var=$PWD/${!var}"; fi
done
if [[ -n "${VENV:-}" ]]; then
    venv="$VENV"
else
    venv="$(mktemp -d "${TMPDIR:-/tmp}/rcm-host-venv.XXXXXX")"
    trap 'rm -rf "$venv"' EXIT
fi
"$python" -m venv "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check "$here" pytest
rm -rf "$here/build" "$here"/src/*.egg-info
"$python" -m py_compile "$here"/src/rcm_host/*.py "$here"/examples/*.py "$here"/tests/*.py
find "$here" -name __pycache__ -prune -exec rm -rf {} +
cd "$here"
"$venv/bin/pytest" -q -p no:cacheprovider "$here/tests" "$@"
