#!/usr/bin/env bash
# The main job on the embedded defaults (no server, no key, no GPU): installs what is missing,
# builds roep, then runs appendix A's demo: Table A.1's three scenarios through the whole
# pipeline (render the view, roep's trained ONNX detector finds the objects, the embedded LLM reasons and
# chooses, the robot moves), printing each reasoning chain and answer, first with the
# structured chain (the default for the 135M model) and then appendix A's own paper chain.
# It ends with the policies' table on the generated levels.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/setup.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
cargo build --release --bin roep
roep=./target/release/roep
for chain in structured paper; do
  for s in scenarios/table_a1_1.toml scenarios/table_a1_2.toml scenarios/table_a1_3.toml; do
    echo
    echo "################ $s, $chain chain ################"
    "$roep" ask --scenario "$s" --chain "$chain" --views target/roep-views/demo "$@"
  done
done
echo
echo "################ Policies on the generated levels (500 episodes each) ################"
exec "$roep" eval --policy passive,ideal,llm --sizes catalog --level all --episodes 500 --quiet
