#!/usr/bin/env bash
# What `--record FILE.mcap` costs `roep eval --policy ideal` with rendered perception: each
# configuration run without and with recording, alternately, RUNS times; medians of wall time
# and their ratio, measured in this one run, and the same for CPU time; then the median of the
# RUNS ratios of each recorded run to the plain run just before it, which a machine whose speed
# drifts over minutes moves less (docs/viewer.md has the numbers).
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
printf '%-34s %9s %9s %7s %9s %9s %7s %9s %9s %8s\n' "perception ($episodes L4 episodes)" "plain s" "record s" "ratio" "plain cpu" "rec cpu" "ratio" "pair wall" "pair cpu" "file MB"
for setup in "--detector roep" "--detector gt --perception mask"; do
  : >"$out/plain"; : >"$out/record"; : >"$out/plain.cpu"; : >"$out/record.cpu"
  for _ in $(seq "$runs"); do
    for mode in plain record; do
      extra=()
      # A recording goes to a new file, as a user's would: truncating the last run's 120 MB
      # inside the timed command freed its blocks there (this disk is mounted with online
      # discard), which moved the recorded time by 10-15% from run to run.
      [ "$mode" = record ] && { rm -f "$out/r.mcap"; sync; extra=(--record "$out/r.mcap"); }
      [ "$mode" = plain ] && sync
      s=$(date +%s.%N)
      # CPU time (user + system, every thread) next to wall time: on this shared 2-core
      # machine the wall time of one command varies by 20-30% from run to run.
      # shellcheck disable=SC2086
      /usr/bin/time -f "%U %S" -o "$out/time" "$bin" eval --policy ideal $setup --level L4 --episodes "$episodes" --quiet "${extra[@]}" >/dev/null
      echo "$(date +%s.%N) - $s" | bc >>"$out/$mode"
      awk '{print $1 + $2}' "$out/time" >>"$out/$mode.cpu"
    done
  done
  p=$(median <"$out/plain"); r=$(median <"$out/record")
  pc=$(median <"$out/plain.cpu"); rc=$(median <"$out/record.cpu")
  mb=$(du -m "$out/r.mcap" | cut -f1)
  pw=$(paste "$out/plain" "$out/record" | awk '{printf "%.6f\n", $2 / $1}' | median)
  pcpu=$(paste "$out/plain.cpu" "$out/record.cpu" | awk '{printf "%.6f\n", $2 / $1}' | median)
  printf '%-34s %9.2f %9.2f %7.3f %9.2f %9.2f %7.3f %9.3f %9.3f %8s\n' "$setup" "$p" "$r" "$(echo "$r / $p" | bc -l)" "$pc" "$rc" "$(echo "$rc / $pc" | bc -l)" "$pw" "$pcpu" "$mb"
done
