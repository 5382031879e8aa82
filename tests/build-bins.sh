#!/usr/bin/env bash
# Builds the workspace's binaries (the processes, the launcher, the bridge, the test rogue) before
# the system tests start them, in the profile the tests were built with (nextest's default: dev).
# `cargo nextest run` builds a package's binaries only for that package's own tests.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
profile="${TORQUELOOP_TEST_PROFILE:-dev}"
"${CARGO:-cargo}" build --workspace --bins --quiet --profile "$profile"
# The tests need not check again (tests/src/lib.rs builds them itself only when run without this).
if [[ -n "${NEXTEST_ENV:-}" ]]; then
  echo "TORQUELOOP_BINS_BUILT=1" >>"$NEXTEST_ENV"
fi
