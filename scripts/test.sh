#!/usr/bin/env bash
# The whole test suite: installs what is missing, then runs every crate's unit tests and the
# end-to-end tests in tests/, with clippy's lints as errors.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/setup.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
# Formatting is part of the contract (rustfmt.toml); it costs a second.
cargo fmt --all --check
# Clippy lints the workspace while the tests are built: clippy-driver compiles the workspace's
# own crates (it is rustc plus clippy's lints) and every dependency is built once. A separate
# `cargo clippy` afterwards type-checks all ~450 dependencies a second time, minutes of a cold
# CI run. This is what `cargo clippy --workspace --all-targets -- -D warnings` checks: every
# target (benches included, built here in the test profile), warnings as errors.
driver="$(command -v clippy-driver || true)"
if [ -z "$driver" ]; then
  echo "clippy-driver is missing: rustup component add clippy" >&2
  exit 1
fi
export RUSTC_WORKSPACE_WRAPPER="$driver"
export CLIPPY_ARGS="-D__CLIPPY_HACKERY__warnings__CLIPPY_HACKERY__"
# A first build (CI's fresh clone) gains nothing from incremental caches and pays for writing
# them. Only when there are none yet: a target directory that already has them (any plain
# `cargo build` or `cargo test` makes them) keeps building incrementally.
if [ ! -d "${CARGO_TARGET_DIR:-$root/target}/debug/incremental" ]; then
  export CARGO_INCREMENTAL=0
fi
cargo test --workspace --all-targets --no-run --quiet
cargo test --workspace --no-fail-fast "$@"
