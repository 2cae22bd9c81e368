#!/usr/bin/env bash
# The main job on the embedded defaults (no server, no key, no GPU): installs what is missing,
# builds roep, then runs appendix A's demo: Table A.1's three scenarios through the whole
# pipeline. The robot renders its view (wgpu), roep's trained ONNX detector finds the objects,
# the embedded SmolLM2-135M with roep's reasoning adapter writes its reasoning and one action
# under the action grammar (every action is the model's), the base drives with the LiDAR
# locomotion controller and the next view is rendered from where it really stopped. It ends
# with the policies on the generated levels, each named by what decided.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/setup.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
cargo build --release --bin roep
roep=./target/release/roep
start=$(date +%s)
for s in scenarios/table_a1_1.toml scenarios/table_a1_2.toml scenarios/table_a1_3.toml; do
  echo
  echo "################ $s: the paper chain on the embedded model ################"
  "$roep" ask --scenario "$s" --chain paper --views target/roep-views/demo "$@"
done
echo
echo "################ Rule baselines and the RL agent on the generated levels (500 episodes each) ################"
"$roep" eval --policy passive,ideal,rl --level all --episodes 500 --quiet
echo
echo "################ The LLM agent on the generated levels (40 episodes each: about a second a decision) ################"
"$roep" eval --policy llm --chain paper --level all --episodes 40 --quiet
echo
echo "the demo took $(( $(date +%s) - start )) s after the build"
