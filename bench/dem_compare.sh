#!/usr/bin/env bash
# Side by side: ejecta's DEM, LIGGGHTS 3.8 and LAMMPS (two granular pair styles) on the benchmark
# bed (50,000 grains of 2 mm, the paper's material, Hertz + tangential history, gravity, walls), at
# rest and during the 100 m/s impact, 1 and 2 ranks / threads, in interleaved rounds.
#
#   bench/dem_compare.sh [BUILD_DIR]     (default: build; needs BUILD_DIR/ejecta and
#                                         BUILD_DIR/bench/dem_bench)
#   ROUNDS=5 (each round runs every engine once, in turn: the table gives the medians and each
#   round's ratio; the machines are shared and drift by ~10 % per hour), STEPS=2000 (timed steps
#   per case), KEEP=1 (keep the work directory), WORK=DIR (reuse a kept work directory: the
#   settled bed and the runs already logged there), ENGINES="liggghts lammps ours" (a subset).
#
# LIGGGHTS runs the deck `ejecta simulate --export-liggghts scenes/bench/bed_50k_2mm.toml` writes,
# changed only by -var overrides: the bed is poured and settled once (2 ranks), then each rank
# count reads it back and runs STEPS steps at rest and, after the projectile, STEPS/4 then STEPS
# steps of the impact, at dt = 5e-6 s and skin 1.2 mm (the run of data/liggghts). LAMMPS runs
# bench/lammps_bed.in on data/liggghts' settled bed at t = 0 (its projectile included), the same
# steps, dt and skin, with `pair_style granular` (Hertz, Mindlin, Tsuji damping) and with the
# classic `gran/hertz/history`. Both engines' own "Loop time" lines give their rates. Ours:
# dem_bench's rows (its own settled bed, its own time step, chosen for 1 % restitution accuracy:
# the last column compares simulated time per wall second, not only steps).
set -euo pipefail

repo=$(cd "$(dirname "$0")/.." && pwd)
build=$(cd "${1:-$repo/build}" && pwd)
steps=${STEPS:-2000}
rounds=${ROUNDS:-5}
engines=${ENGINES:-liggghts lammps ours}
dt_peer=5e-6
skin_peer=0.0012
uses() { [[ " $engines " == *" $1 "* ]]; }

# need COMMAND PACKAGE: install PACKAGE from Debian when COMMAND is missing (as root), else exit 77.
need() {
  command -v "$1" > /dev/null 2>&1 && return
  if [ "$(id -u)" = 0 ] && command -v apt-get > /dev/null 2>&1; then
    echo "installing $2 (Debian package)" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq > /dev/null
    apt-get install -y -qq --no-install-recommends "$2" > /dev/null
  else
    echo "$1 is not installed (apt-get install $2 as root)" >&2
    exit 77
  fi
}
uses liggghts && need liggghts liggghts
uses lammps && need lmp lammps
for f in "$build/ejecta" "$build/bench/dem_bench"; do
  [ -x "$f" ] || { echo "missing $f (build the ejecta_cli and dem_bench targets)" >&2; exit 2; }
done

mpi=(mpirun)
[ "$(id -u)" = 0 ] && mpi+=(--allow-run-as-root)
mpi+=(--oversubscribe)

if [ -n "${WORK:-}" ]; then
  work=$(cd "$WORK" && pwd)
else
  work=$(mktemp -d /tmp/dem_compare.XXXXXX)
  [ "${KEEP:-0}" = 1 ] || trap 'rm -rf "$work"' EXIT
fi
cd "$work"

if uses liggghts; then
  "$build/ejecta" simulate "$repo/scenes/bench/bed_50k_2mm.toml" --export-liggghts . 2> /dev/null
  if [ ! -f ejecta_bed.restart ]; then
    echo "LIGGGHTS: pouring and settling the bed (2 ranks) ..." >&2
    t0=$(date +%s)
    "${mpi[@]}" -np 2 liggghts -in in.ejecta -var settle_only 1 > settle.log 2>&1
    echo "  $(grep -a 'ejecta: bed settled' settle.log), $(( $(date +%s) - t0 )) s wall" >&2
  fi
fi
if uses lammps && [ ! -s lammps_bed.data ]; then
  # data/liggghts' t = 0 dump (id type x y z vx vy vz radius) as a LAMMPS data file, atom_style
  # sphere: the bed 2700 kg/m^3, type 2 (the projectile) 1000 kg/m^3.
  zcat "$repo/data/liggghts/dump_50k_v100.000000.txt.gz" | awk '
    NR >= 6 && NR <= 8 { lo[NR - 5] = $1; hi[NR - 5] = $2 }
    NR > 9 { k++; line[k] = $0 }
    END {
      print "LAMMPS data file: data/liggghts/dump_50k_v100.000000.txt.gz\n"
      print k " atoms\n2 atom types\n"
      print lo[1], hi[1], "xlo xhi"; print lo[2], hi[2], "ylo yhi"; print lo[3], hi[3], "zlo zhi"
      print "\nAtoms # sphere\n"
      for (i = 1; i <= k; i++) { split(line[i], f, " ")
        print f[1], f[2], 2 * f[9], (f[2] == 2 ? 1000 : 2700), f[3], f[4], f[5] }
      print "\nVelocities\n"
      for (i = 1; i <= k; i++) { split(line[i], f, " "); print f[1], f[6], f[7], f[8], 0, 0, 0 }
    }' > lammps_bed.data
fi

# rate STEPS ATOMS LOG: particle-steps/s of the run of STEPS steps with ATOMS atoms (ATOMS "any":
# the last such run). LIGGGHTS and LAMMPS print the same "Loop time" line.
rate() {
  awk -v s="$1" -v n="$2" '/^Loop time of/ && $9 == s && (n == "any" || $12 == n) {
    r = s * $12 / $4 } END { if (r == "") exit 1; printf "%.4g", r }' "$3"
}
median() { tr ' ' '\n' | grep . | sort -g | awk '{ a[NR] = $1 } END {
  if (NR == 0) exit 1; printf "%.4g", NR % 2 ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2 }'; }
# | case | threads | particle-steps/s | dt (s) | ...
ours() {
  awk -F'|' -v c="$1" -v t="$2" -v col="$3" '{ gsub(/^ +| +$/, "", $2); gsub(/ /, "", $3) }
    $2 == c && $3 == t { gsub(/ /, "", $(col)); print $(col); exit }' "$4"
}
# timed LOG: how many runs of STEPS steps LOG holds (0 when there is no LOG).
timed() {
  local c
  c=$(grep -ac "^Loop time of .* for $steps steps" "$1" 2> /dev/null) || true
  echo "${c:-0}"
}

# rates[ENGINE_PHASE_RANKS] = one rate per round, space-separated, in round order.
declare -A rates dts
peers=()
uses liggghts && peers+=(liggghts)
uses lammps && peers+=(lammps_granular lammps_hertz_history)
for r in $(seq "$rounds"); do
  if uses liggghts; then
    for np in 1 2; do
      log=liggghts${np}_$r.log
      if [ "$(timed "$log")" -lt 2 ]; then
        echo "LIGGGHTS (round $r of $rounds): $np rank(s), at rest and in the impact ..." >&2
        "${mpi[@]}" -np "$np" liggghts -in in.ejecta -var from_restart 1 -var dt_impact $dt_peer \
          -var skin_impact $skin_peer -var rest_steps "$steps" -var bench_steps "$steps" \
          > "$log" 2>&1
      fi
      atoms=$(awk '/^Loop time of/ { n = $12 } END { print n }' "$log")
      rates[liggghts_rest_$np]+=" $(rate "$steps" 50000 "$log")"
      rates[liggghts_impact_$np]+=" $(rate "$steps" "$atoms" "$log")"
    done
  fi
  if uses lammps; then
    for style in granular hertz_history; do
      for np in 1 2; do
        for phase in rest impact; do
          log=lammps_${style}_$phase${np}_$r.log
          if [ "$(timed "$log")" -lt 1 ]; then
            echo "LAMMPS (round $r of $rounds): $style, $phase, $np rank(s) ..." >&2
            "${mpi[@]}" -np "$np" lmp -log none -in "$repo/bench/lammps_bed.in" \
              -var data lammps_bed.data -var style $style -var phase $phase -var steps "$steps" \
              > "$log" 2>&1
          fi
          rates[lammps_${style}_${phase}_$np]+=" $(rate "$steps" any "$log")"
        done
      done
    done
  fi
  if uses ours; then
    if [ ! -s ours_$r.txt ]; then
      echo "ejecta (round $r of $rounds): dem_bench (its own bed, settled once), the same cases ..." >&2
      "$build/bench/dem_bench" --grains 50000 --radius 2e-3 --bed ours_bed.bin --cases 0,1,2,3 \
        --steps "$steps" > ours_$r.txt
    fi
    for phase in rest impact; do
      case=$([ $phase = rest ] && echo "settled bed, scene effects" || echo "100 m/s impact, scene effects")
      for n in 1 2; do
        rates[ours_${phase}_$n]+=" $(ours "$case" "$n" 4 ours_$r.txt)"
        dts[${phase}_$n]=$(ours "$case" "$n" 5 ours_$r.txt)
      done
    done
  fi
done

# The table: every engine's median; ours over the fastest peer's median, and per round over that
# round's fastest peer.
header="| phase | ranks / threads |"
rule="|---|---|"
for p in "${peers[@]}"; do header+=" $p |"; rule+="---|"; done
if uses ours; then
  header+=" ejecta (dt) |"
  rule+="---|"
  if [ ${#peers[@]} -gt 0 ]; then
    header+=" ejecta / fastest peer | each round | simulated time per wall s, ejecta / fastest |"
    rule+="---|---|---|"
  fi
fi
printf '\nparticle-steps per second; the peers at dt = %s s, medians of %s rounds\n\n%s\n%s\n' \
  "$dt_peer" "$rounds" "$header" "$rule"
for phase in rest impact; do
  name=$([ $phase = rest ] && echo "settled bed" || echo "100 m/s impact")
  for n in 1 2; do
    row="| $name | $n |"
    best=0
    for p in "${peers[@]}"; do
      m=$(echo "${rates[${p}_${phase}_$n]}" | median)
      row+=" $m |"
      best=$(awk -v a="$best" -v b="$m" 'BEGIN { print (b > a ? b : a) }')
    done
    if uses ours; then
      o=$(echo "${rates[ours_${phase}_$n]}" | median)
      row+=" $o (${dts[${phase}_$n]} s) |"
      if [ ${#peers[@]} -gt 0 ]; then
        # per round: ours / max over the peers of that round
        each=$(for p in "${peers[@]}" ours; do echo "${rates[${p}_${phase}_$n]}"; done | awk '
          { for (i = 1; i <= NF; i++) v[NR, i] = $i; if (NF > nr) nr = NF; rows = NR }
          END { for (i = 1; i <= nr; i++) { b = 0
                  for (j = 1; j < rows; j++) if (v[j, i] > b) b = v[j, i]
                  printf "%s%.2f", (i > 1 ? " / " : ""), v[rows, i] / b } }')
        row+=$(awk -v o="$o" -v b="$best" -v dt="${dts[${phase}_$n]}" -v dp="$dt_peer" -v e="$each" \
          'BEGIN { printf " **%.2fx** | %s | %.2fx |", o / b, e, o * dt / (b * dp) }')
      fi
    fi
    echo "$row"
  done
done
echo
echo "(machine: $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg) at the end; work dir $work)"
