#!/usr/bin/env bash
# One command that reproduces vision/models/roep-det: renders the datasets that
# vision/train/config.json names (with the repository's own `roep dataset`), trains on two CPU
# threads and writes the model, its config, metrics and checksums.
#
#   bash vision/train/reproduce.sh [OUT_DIR]      # default: vision/models/roep-det
#
# Needs about 14 GB of disk for the renders and their decoded copies (under target/det/data),
# and a Python environment with vision/train/requirements.txt (made in target/det-venv).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$root"
out="${1:-vision/models/roep-det}"
det="$root/target/det"
venv="$root/target/det-venv"
bash scripts/setup.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
cargo build --release --quiet
if [ ! -x "$venv/bin/python" ]; then python3 -m venv "$venv"; fi
"$venv/bin/pip" install -q --disable-pip-version-check -r vision/train/requirements.txt
# Each dataset: `roep dataset` flags from the config, written once.
"$venv/bin/python" - "$det" <<'PY' | while read -r dir flags; do
import json, sys
for d, cmd in json.load(open("vision/train/config.json"))["datasets"].items():
    print(sys.argv[1] + "/" + d, cmd.removeprefix("roep dataset "))
PY
  if [ ! -s "$dir/annotations.json" ]; then
    echo "rendering $dir ($flags)" >&2
    # shellcheck disable=SC2086
    target/release/roep dataset $flags --out "$dir"
  fi
done
"$venv/bin/python" vision/train/train.py --config vision/train/config.json --data-root "$det" --out "$out"
