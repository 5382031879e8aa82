#!/usr/bin/env bash
# Makes the Python environment the tests check torqueloop with: a virtual environment under the
# target directory holding the pinned independent readers and clients of tests/requirements.txt
# (PyPI mcap, hdrhistogram, a WebSocket client, the iceoryx2 bindings). Never touches the system
# Python. Prints the environment's interpreter on stdout; under nextest (a setup script) it also
# hands it to every test as TORQUELOOP_PYTHON.
#
#   tests/python-env.sh            # make or refresh target/pyenv, print its python
#   TORQUELOOP_PYENV=DIR tests/python-env.sh   # somewhere else
#
# Needs only python3 (3.9 or newer, with its venv module: Debian's python3-venv) and access to
# PyPI the first time; later calls are a hash check.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
target="${CARGO_TARGET_DIR:-$root/target}"
case "$target" in /*) ;; *) target="$root/$target" ;; esac
env_dir="${TORQUELOOP_PYENV:-$target/pyenv}"
requirements="$root/tests/requirements.txt"
python="${TORQUELOOP_BASE_PYTHON:-python3}"

mkdir -p "$(dirname "$env_dir")"
if ! command -v "$python" >/dev/null 2>&1; then
  echo "python-env: $python not found: install Python 3.9 or newer with its venv module (Debian: apt install python3-venv)" >&2
  exit 1
fi

# One maker at a time: parallel test processes that start this wait for the first.
exec 9>"$env_dir.lock"
flock 9

# What the environment was made from: the requirements and the interpreter's version.
want="$(cat "$requirements"; "$python" -c 'import sys; print(sys.version)')"
want_hash="$(printf '%s' "$want" | sha256sum | cut -d' ' -f1)"
stamp="$env_dir/.torqueloop-stamp"
if [[ ! -x "$env_dir/bin/python" || "$(cat "$stamp" 2>/dev/null)" != "$want_hash" ]]; then
  echo "python-env: making $env_dir from tests/requirements.txt (pinned; once)" >&2
  rm -rf "$env_dir"
  if ! "$python" -m venv "$env_dir" >&2; then
    echo "python-env: '$python -m venv' failed: install Python's venv module (Debian: apt install python3-venv)" >&2
    rm -rf "$env_dir"
    exit 1
  fi
  if ! "$env_dir/bin/python" -m pip install --quiet --disable-pip-version-check \
      --require-virtualenv -r "$requirements" >&2; then
    echo "python-env: installing tests/requirements.txt into $env_dir failed (is PyPI reachable?)" >&2
    rm -rf "$env_dir"
    exit 1
  fi
  printf '%s' "$want_hash" >"$stamp"
fi

echo "$env_dir/bin/python"
if [[ -n "${NEXTEST_ENV:-}" ]]; then
  echo "TORQUELOOP_PYTHON=$env_dir/bin/python" >>"$NEXTEST_ENV"
fi
