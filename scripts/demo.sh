#!/usr/bin/env bash
# The main job on the embedded defaults (no server, no key, no GPU): installs what is missing,
# builds roep, and evaluates the rule baselines on the thesis's levels and Table A.1's scenarios.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/setup.sh
cargo build --release --bin roep
exec ./target/release/roep eval --policy passive,random,exhaustive,ideal --level all --episodes 2000 --scenarios scenarios "$@"
