#!/usr/bin/env bash
# What `--record FILE.mcap` costs `roep eval --policy ideal` with rendered perception: each
# configuration run without and with recording, alternately, RUNS times; medians of wall time
# and their ratio, measured in this one run (docs/viewer.md has the numbers).
#   bash scripts/bench_record.sh [RUNS] [EPISODES]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
runs="${1:-5}"
episodes="${2:-100}"
bin="${ROEP_BIN:-target/debug/roep}"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
median() { sort -n | awk '{a[NR]=$1} END {print (NR%2 ? a[(NR+1)/2] : (a[NR/2]+a[NR/2+1])/2)}'; }
printf '%-34s %10s %10s %7s %9s\n' "perception ($episodes L4 episodes)" "plain s" "record s" "ratio" "file MB"
for setup in "--detector roep" "--detector gt --perception mask"; do
  : >"$out/plain"; : >"$out/record"
  for _ in $(seq "$runs"); do
    for mode in plain record; do
      extra=()
      [ "$mode" = record ] && extra=(--record "$out/r.mcap")
      s=$(date +%s.%N)
      # shellcheck disable=SC2086
      "$bin" eval --policy ideal $setup --level L4 --episodes "$episodes" --quiet "${extra[@]}" >/dev/null
      echo "$(date +%s.%N) - $s" | bc >>"$out/$mode"
    done
  done
  p=$(median <"$out/plain"); r=$(median <"$out/record")
  mb=$(du -m "$out/r.mcap" | cut -f1)
  printf '%-34s %10.2f %10.2f %7.3f %9s\n' "$setup" "$p" "$r" "$(echo "$r / $p" | bc -l)" "$mb"
done
