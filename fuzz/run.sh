#!/usr/bin/env bash
# Builds the libFuzzer targets with clang (-fsanitize=fuzzer,address,undefined) straight from the
# sources (not through CMake's library, which is built with g++) and runs each for a bounded time.
#
#   fuzz/run.sh                 # every target, 60 s each
#   FUZZ_SECONDS=300 fuzz/run.sh cine   # targets: cine, mraw, shot (shot.toml parser), frames (loader)
#
# Environment: FUZZ_SECONDS (per target, default 60), FUZZ_OUT (build and working corpus, default
# build-fuzz/ in the repository, ignored by git), CLANGXX (default clang++-14, else clang++),
# FUZZ_JOBS (parallel libFuzzer workers per target, default 1: the machine is shared).
# Seeds: fuzz/corpus/<target>/ (small, committed); new inputs go to $FUZZ_OUT/corpus/<target>/.
# Findings: $FUZZ_OUT/artifacts/<target>-crash-*; copy each into tests/data/<target>/ as a
# regression input (tests/cine_test.cpp reads tests/data/cine/*.cine) and fix the reader.
# Exit status: 0 when no target found anything, 1 otherwise.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
seconds=${FUZZ_SECONDS:-60}
out=${FUZZ_OUT:-$root/build-fuzz}
jobs=${FUZZ_JOBS:-1}
cxx=${CLANGXX:-$(command -v clang++-14 || command -v clang++ || true)}
if [[ -z "$cxx" ]]; then
  echo "fuzz/run.sh: clang++ not found (Debian: apt-get install clang-14 libclang-rt-14-dev)" >&2
  exit 2
fi

opencv_cflags="$(pkg-config --cflags opencv4 eigen3)"
# -DNDEBUG as in the shipped build: toml++ 3.3.0 has a debug assert in parse_key() that fires on
# "[=" before its own syntax error (found by the shot target; tests/io_test.cpp keeps the input).
flags=(-std=c++20 -g -O1 -fno-omit-frame-pointer -DNDEBUG
       -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined
       -I"$root/include" $opencv_cflags -DEJECTA_VERSION="\"fuzz\"")

# target name -> sources (besides fuzz/<name>_fuzz.cpp) and libraries.
# shot and frames link the core and stages targets' sources, the analysis driver (with its status
# ladder and PSF noise shape) and io (parse_shot and open_frames reach most stages).
lib_sources="$(cd "$root" && echo src/core/*.cpp src/stages/*.cpp) src/analysis/analysis.cpp src/analysis/frame_reading.cpp src/analysis/window_status.cpp src/analysis/psf_noise_shape.cpp src/io/io.cpp"
lib_libs="$(pkg-config --libs opencv4 fftw3 libpng libdeflate) -lceres -lglog -ltiff -lz -ldl"
declare -A sources=( [cine]="src/stages/cine.cpp" [mraw]="src/stages/mraw.cpp" [shot]="$lib_sources" [frames]="$lib_sources" )
declare -A libs=( [cine]="-lopencv_core" [mraw]="-lopencv_core" [shot]="$lib_libs" [frames]="$lib_libs" )

targets=("$@")
if [[ ${#targets[@]} -eq 0 ]]; then targets=("${!sources[@]}"); fi

mkdir -p "$out/artifacts"
declare -A compiled=()
status=0
for t in "${targets[@]}"; do
  if [[ -z "${sources[$t]+x}" ]]; then echo "fuzz/run.sh: unknown target '$t'" >&2; exit 2; fi
  echo "== building $t with $cxx"
  # The library sources are compiled once per run of this script and shared by the targets.
  objects=()
  for s in ${sources[$t]}; do
    o="$out/obj/$(basename "$s" .cpp).o"
    if [[ -z "${compiled[$o]+x}" ]]; then
      mkdir -p "$out/obj"
      "$cxx" "${flags[@]}" -c "$root/$s" -o "$o"
      compiled[$o]=1
    fi
    objects+=("$o")
  done
  "$cxx" "${flags[@]}" "$root/fuzz/${t}_fuzz.cpp" "${objects[@]}" ${libs[$t]} -o "$out/${t}_fuzz"
  mkdir -p "$out/corpus/$t"
  echo "== fuzzing $t for ${seconds} s"
  set +e
  parallel=()
  if [[ $jobs -gt 1 ]]; then parallel=(-jobs="$jobs" -workers="$jobs"); fi
  "$out/${t}_fuzz" -max_total_time="$seconds" -rss_limit_mb=1024 -max_len=65536 -timeout=10 \
    "${parallel[@]}" -print_final_stats=1 \
    -artifact_prefix="$out/artifacts/${t}-" "$out/corpus/$t" "$root/fuzz/corpus/$t" \
    > "$out/${t}.log" 2>&1
  rc=$?
  set -e
  tail -n 15 "$out/${t}.log"
  if [[ $rc -ne 0 ]] || compgen -G "$out/artifacts/${t}-*" > /dev/null; then
    echo "== $t: FINDINGS (exit $rc), see $out/artifacts/ and $out/${t}.log"
    status=1
  else
    echo "== $t: nothing found in ${seconds} s"
  fi
done
exit $status
