# Shared set-up for tools/demo and tools/test: install what is missing, configure, build.
# Sourced, not run. Honours BUILD_DIR (default build), CMAKE_EXTRA (extra -D flags) and
# EJECTA_TARGETS (build only these targets; default all).

EJECTA_PACKAGES=(
  build-essential cmake pkg-config
  libopencv-dev libfftw3-dev libceres-dev libeigen3-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libtomlplusplus-dev nlohmann-json3-dev libcli11-dev
  libtiff-dev libpng-dev libdeflate-dev zlib1g-dev libomp-dev
  libplplot-dev plplot-driver-cairo
  pybind11-dev python3-dev python3-numpy python3-pytest
)

ejecta_install_missing() {
  local missing=()
  local wanted=("$@")
  ((${#wanted[@]})) || wanted=("${EJECTA_PACKAGES[@]}")
  for p in "${wanted[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  ((${#missing[@]})) || return 0
  echo "Installing missing Debian packages: ${missing[*]}" >&2
  local sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $sudo apt-get update -qq >/dev/null
  $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
}

# Optional packages: installed when possible, their tests skipped when not (e.g. the browser test).
ejecta_install_optional() {
  ejecta_install_missing "$@" 2>/dev/null || echo "optional packages unavailable ($*): their tests are skipped" >&2
}

ejecta_build() {
  local dir="${BUILD_DIR:-build}"
  local jobs
  jobs=$(nproc 2>/dev/null || echo 2)
  if [ ! -f "$dir/CMakeCache.txt" ]; then
    cmake -S . -B "$dir" -DCMAKE_BUILD_TYPE=Release ${CMAKE_EXTRA:-} >/dev/null
  elif command -v chromium >/dev/null &&
    grep -q '^CHROMIUM:FILEPATH=CHROMIUM-NOTFOUND$' "$dir/CMakeCache.txt"; then
    # Configured before chromium was installed (tools/demo runs before tools/test installs it):
    # configure again, with the cached settings, so that the browser test is added.
    cmake "$dir" >/dev/null
  elif [ -f /usr/lib/cmake/pybind11/pybind11Config.cmake ] &&
    grep -q '^pybind11_DIR:PATH=pybind11_DIR-NOTFOUND$' "$dir/CMakeCache.txt"; then
    # Configured before pybind11 was installed: configure again so that the Python module is built.
    cmake "$dir" >/dev/null
  fi
  local targets=()
  for t in ${EJECTA_TARGETS:-}; do targets+=(--target "$t"); done
  cmake --build "$dir" -j "$jobs" "${targets[@]}" -- --no-print-directory
}
