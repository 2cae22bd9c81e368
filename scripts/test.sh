#!/usr/bin/env bash
# The whole test suite: installs what is missing, then runs every crate's unit tests and the
# end-to-end tests in tests/.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/setup.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
# Formatting is part of the contract (rustfmt.toml); it costs a second.
cargo fmt --all --check
status=0
cargo test --workspace --no-fail-fast "$@" || status=$?
# Lints after the tests, so that a failing test is reported first; warnings are errors.
cargo clippy --workspace --all-targets --quiet -- -D warnings || status=$?
exit "$status"
