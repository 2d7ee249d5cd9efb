#!/usr/bin/env bash
# Whole-process cost of `ejecta analyse` against the floor of decoding the same frames.
#
# Renders scenes/bench/analysis_480x300.toml once (300 frames of 480 x 300, 8-bit PNG), then runs,
# interleaved in each round so that all three see the same machine noise:
#   floor    build/bench/decode_floor FRAMES   (cv::imread of each file; links only OpenCV)
#   analyse  build/ejecta analyse SHOT -q      (the whole process: start-up, decode, analysis, write)
#   help     build/ejecta --help               (start-up alone)
# and prints each one's median wall time and the ratios analyse / floor and help / floor. With
# NUMPY=1 each round also runs bench/numpy_pipeline.py (the paper's method in numpy and scipy, under
# /usr/bin/python3 with Pillow) on the same frames, and the table gives numpy / analyse.
# With BATCH=N it then runs `ejecta batch` over N copies of the shot (a manifest naming it N times)
# on 1 and on 2 jobs, interleaved, and prints the speed-up of 2 jobs over 1.
#   bench/process_floor.sh [BUILD_DIR]         (default build; ROUNDS=N, default 7; KEEP=DIR keeps
#                                               the rendered shot there and reuses it; BATCH=N,
#                                               default 0: no batch; BATCH_ROUNDS, default 3)
set -euo pipefail
cd "$(dirname "$0")/.."
build=${1:-build}
rounds=${ROUNDS:-7}
ejecta=$build/ejecta
floor=$build/bench/decode_floor
for exe in "$ejecta" "$floor"; do
  [[ -x $exe ]] || { echo "process_floor.sh: $exe not built (cmake --build $build --target ejecta_cli decode_floor)" >&2; exit 2; }
done
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
shot=${KEEP:-$work/shot}
[[ -f $shot/shot.toml ]] || "$ejecta" render scenes/bench/analysis_480x300.toml --out "$shot" > /dev/null 2>&1
frames=$shot/frames

now() { date +%s.%N; }
run() {  # name command...: appends the wall seconds to $work/name
  local name=$1 t0 t1
  shift
  t0=$(now)
  "$@" > /dev/null 2>&1
  t1=$(now)
  echo "$t1 - $t0" | bc -l >> "$work/$name"
}
median() { sort -g "$work/$1" | awk '{v[NR] = $1} END {print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2}'; }

"$floor" "$frames" > /dev/null  # the page cache
for ((i = 0; i < rounds; i++)); do
  run floor "$floor" "$frames"
  run analyse "$ejecta" analyse "$shot/shot.toml" -q --out "$work/results"
  run help "$ejecta" --help
  if [[ ${NUMPY:-0} == 1 ]]; then run numpy /usr/bin/python3 bench/numpy_pipeline.py "$shot"; fi
done
f=$(median floor) a=$(median analyse) h=$(median help)
n=$(ls "$frames" | wc -l)
printf 'shot: %s frames of %s, %d rounds interleaved, medians\n' "$n" \
  "$(file -b "$(ls -d "$frames"/* | head -1)" | cut -d, -f2 | tr -d ' ')" "$rounds"
printf '%-28s %8s %12s\n' process "wall (s)" "/ floor"
printf '%-28s %8.3f %12.2f\n' "decode only (floor)" "$f" 1
printf '%-28s %8.3f %12.2f\n' "ejecta analyse" "$a" "$(echo "$a / $f" | bc -l)"
printf '%-28s %8.3f %12.2f\n' "ejecta --help (start-up)" "$h" "$(echo "$h / $f" | bc -l)"
if [[ ${NUMPY:-0} == 1 ]]; then
  p=$(median numpy)
  printf '%-28s %8.3f %12.2f   (%.2fx the analyse time)\n' "numpy/scipy pipeline" "$p" \
    "$(echo "$p / $f" | bc -l)" "$(echo "$p / $a" | bc -l)"
fi

batch=${BATCH:-0}
if ((batch > 0)); then
  manifest=$work/batch.toml
  for ((k = 1; k <= batch; k++)); do
    printf '[[shot]]\npath = "%s"\noverride = { name = "copy%02d" }\n' "$shot/shot.toml" "$k"
  done > "$manifest"
  for ((i = 0; i < ${BATCH_ROUNDS:-3}; i++)); do
    run jobs1 "$ejecta" batch "$manifest" --out "$work/batch1" --jobs 1 --force -q
    run jobs2 "$ejecta" batch "$manifest" --out "$work/batch2" --jobs 2 --force -q
  done
  b1=$(median jobs1) b2=$(median jobs2)
  printf '\nbatch of %d copies, %d rounds interleaved, medians\n' "$batch" "${BATCH_ROUNDS:-3}"
  printf '%-28s %8.3f\n' "ejecta batch --jobs 1" "$b1"
  printf '%-28s %8.3f %12s\n' "ejecta batch --jobs 2" "$b2" "$(printf '%.2fx' "$(echo "$b1 / $b2" | bc -l)")"
fi
