#!/usr/bin/env bash
# Side by side: LIGGGHTS 3.8 and ejecta's DEM on the benchmark scene (scenes/bench/bed_50k_2mm.toml:
# 50,000 grains of 2 mm, the paper's material, Hertz + tangential history, gravity, walls), at
# rest and during the 100 m/s impact, 1 and 2 ranks / threads.
#
#   bench/liggghts_compare.sh [BUILD_DIR]     (default: build; needs BUILD_DIR/ejecta and
#                                              BUILD_DIR/bench/dem_bench)
#   STEPS=2000 (timed steps per case), KEEP=1 (keep the work directory),
#   WORK=DIR (reuse a kept work directory: the settled beds and the runs already logged there),
#   OURS=FILE (dem_bench's output from an earlier run instead of running it),
#   ROUNDS=3 (LIGGGHTS at 1 and 2 ranks, then ours, that many times in turn: the table gives
#   the medians and each round's ratio; the machines are shared and drift by ~10 % per hour)
#
# LIGGGHTS runs the deck `ejecta simulate --export-liggghts` writes, unchanged, with -var
# overrides only: the bed is poured and settled once (2 ranks, settle_only 1), then each rank
# count reads it back (from_restart 1) and runs STEPS steps at rest (rest_steps) and, after the
# projectile, STEPS/4 then STEPS steps of the impact (bench_steps), at dt = 5e-6 s and skin 1.2 mm
# as in the run of data/liggghts (its README). Its own "Loop time" lines give the rates. Ours:
# dem_bench's rows (its own settled bed, its own time step: chosen for accuracy, so the last
# column compares simulated time per wall second, not only steps).
set -euo pipefail

repo=$(cd "$(dirname "$0")/.." && pwd)
build=$(cd "${1:-$repo/build}" && pwd)
steps=${STEPS:-2000}
dt_lig=5e-6
skin_lig=0.0012

if ! command -v liggghts > /dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get > /dev/null 2>&1; then
    echo "installing liggghts (Debian package)" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq > /dev/null
    apt-get install -y -qq --no-install-recommends liggghts > /dev/null
  else
    echo "liggghts is not installed (apt-get install liggghts as root)" >&2
    exit 77
  fi
fi
for f in "$build/ejecta" "$build/bench/dem_bench"; do
  [ -x "$f" ] || { echo "missing $f (build the ejecta_cli and dem_bench targets)" >&2; exit 2; }
done

mpi=(mpirun)
[ "$(id -u)" = 0 ] && mpi+=(--allow-run-as-root)
mpi+=(--oversubscribe)

if [ -n "${WORK:-}" ]; then
  work=$(cd "$WORK" && pwd)
else
  work=$(mktemp -d /tmp/liggghts_compare.XXXXXX)
  [ "${KEEP:-0}" = 1 ] || trap 'rm -rf "$work"' EXIT
fi
"$build/ejecta" simulate "$repo/scenes/bench/bed_50k_2mm.toml" --export-liggghts "$work" 2> /dev/null
cd "$work"

if [ ! -f ejecta_bed.restart ]; then
  echo "LIGGGHTS: pouring and settling the bed (2 ranks) ..." >&2
  t0=$(date +%s)
  "${mpi[@]}" -np 2 liggghts -in in.ejecta -var settle_only 1 > settle.log 2>&1
  echo "  $(grep -a 'ejecta: bed settled' settle.log), $(( $(date +%s) - t0 )) s wall" >&2
fi

# rate STEPS ATOMS LOG: particle-steps/s of the run of STEPS steps with ATOMS atoms.
rate() {
  awk -v s="$1" -v n="$2" '/^Loop time of/ && $9 == s && $12 == n { r = s * n / $4 } END {
    if (r == "") exit 1; printf "%.4g", r }' "$3"
}
rounds=${ROUNDS:-3}
median() { tr ' ' '\n' | grep . | sort -g | awk '{ a[NR] = $1 } END {
  if (NR == 0) exit 1; printf "%.4g", NR % 2 ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2 }'; }
# | case | threads | particle-steps/s | dt (s) | ...
ours() {
  awk -F'|' -v c="$1" -v t="$2" -v col="$3" '{ gsub(/^ +| +$/, "", $2); gsub(/ /, "", $3) }
    $2 == c && $3 == t { gsub(/ /, "", $(col)); print $(col); exit }' "$4"
}
declare -A lig our dts
for r in $(seq "$rounds"); do
  for np in 1 2; do
    log=run${np}_$r.log
    if ! grep -aq "^Loop time of .* for $steps steps with .* atoms" "$log" 2> /dev/null ||
       [ "$(grep -ac "^Loop time of .* for $steps steps" "$log")" -lt 2 ]; then
      echo "LIGGGHTS (round $r of $rounds): $np rank(s), $steps steps at rest and $steps during the impact ..." >&2
      "${mpi[@]}" -np "$np" liggghts -in in.ejecta -var from_restart 1 -var dt_impact $dt_lig \
        -var skin_impact $skin_lig -var rest_steps "$steps" -var bench_steps "$steps" \
        > "$log" 2>&1
    fi
    atoms=$(awk '/^Loop time of/ { n = $12 } END { print n }' "$log")
    lig[rest$np]+=" $(rate "$steps" 50000 "$log")"
    lig[impact$np]+=" $(rate "$steps" "$atoms" "$log")"
  done
  if [ -n "${OURS:-}" ]; then
    cp "$OURS" ours_$r.txt
  elif [ ! -s ours_$r.txt ]; then
    echo "ours (round $r of $rounds): dem_bench (its own bed, settled once), the same cases ..." >&2
    "$build/bench/dem_bench" --grains 50000 --radius 2e-3 --bed ours_bed.bin --cases 0,1,2,3 \
      --steps "$steps" > ours_$r.txt
  fi
  for phase in rest impact; do
    case=$([ $phase = rest ] && echo "settled bed, scene effects" || echo "100 m/s impact, scene effects")
    for n in 1 2; do
      our[$phase$n]+=" $(ours "$case" "$n" 4 ours_$r.txt)"
      dts[$phase$n]=$(ours "$case" "$n" 5 ours_$r.txt)
    done
  done
done

printf '\n| phase | ranks/threads | LIGGGHTS particle-steps/s (dt %s s) | ours particle-steps/s (dt) | per step ours/LIGGGHTS | each round | simulated time per wall s, ours/LIGGGHTS |\n' $dt_lig
printf '|---|---|---|---|---|---|---|\n'
for phase in rest impact; do
  name=$([ $phase = rest ] && echo "settled bed" || echo "100 m/s impact")
  for n in 1 2; do
    l=$(echo "${lig[$phase$n]}" | median)
    o=$(echo "${our[$phase$n]}" | median)
    each=$(paste -d' ' <(echo "${our[$phase$n]}" | tr ' ' '\n' | grep .) \
      <(echo "${lig[$phase$n]}" | tr ' ' '\n' | grep .) | awk '{ printf "%s%.2f", (NR > 1 ? " / " : ""), $1 / $2 }')
    awk -v p="$name" -v n="$n" -v o="${o:-0}" -v dt="${dts[$phase$n]:-0}" -v l="$l" -v dl="$dt_lig" \
      -v each="$each" 'BEGIN {
      printf "| %s | %d | %.3g | %.3g (%.3g s) | %.2f | %s | %.2f |\n", p, n, l, o, dt, o / l, each,
        o * dt / (l * dl) }'
  done
done
echo "(medians of $rounds rounds, each LIGGGHTS at 1 and 2 ranks then ours)"
echo "(machine: $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg); work dir $work)"
