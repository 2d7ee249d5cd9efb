#!/usr/bin/env bash
# Loads reports in headless Chromium from local files: for each page a screenshot that must not be
# blank, and the DOM after load, whose title the page's own script ends with
# "[images N, broken M]" (M: images with naturalWidth 0): N >= 1 and M = 0 are required, and the
# page's text must hold the run's first theta_c as its JSON has it (4 decimals).
#   tests/browser/screenshot.sh REPORT.html [OUT.png]   one page (no number check)
#   tests/browser/screenshot.sh --ejecta BIN [OUTDIR]   (ctest) with `BIN`: analyses
#       data_synthetic/default (analyse --report), runs a batch of it twice plus a failing shot
#       (batch --report) and a particle analysis of two patterned dumps written here
#       (particles --report); checks the shot, batch and simulation pages; screenshots in OUTDIR
# With --install, installs Debian's `chromium` when missing (large: ~100 MB). Exit 0 on success,
# 1 when a page renders blank, has a broken image or lacks its numbers, 77 (skip) when chromium
# is absent.
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
install=0
if [[ "${1:-}" == "--install" ]]; then install=1; shift; fi

chromium_bin="$(command -v chromium || command -v chromium-browser || true)"
if [[ -z "$chromium_bin" && "$install" == 1 ]]; then
  sudo_cmd=""; [[ "$(id -u)" != 0 ]] && sudo_cmd="sudo"
  $sudo_cmd apt-get install -y --no-install-recommends chromium >/dev/null
  chromium_bin="$(command -v chromium || true)"
fi
if [[ -z "$chromium_bin" ]]; then
  echo "screenshot.sh: chromium not installed (rerun with --install); skipped" >&2
  exit 77
fi

work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

# check_page REPORT.html OUT.png [RESULT.json KIND]: screenshot + DOM in one Chromium run.
check_page() {
  local report="$1" out="$2" numbers="${3:-}" kind="${4:-}"
  local url="file://$(realpath "$report")" profile
  profile="$(mktemp -d -p "$work")"
  rm -f "$out"
  timeout 60 "$chromium_bin" --headless --no-sandbox --disable-gpu --disable-background-networking \
    --disable-component-update --disable-sync --no-first-run --user-data-dir="$profile" \
    --hide-scrollbars --screenshot="$out" --dump-dom --window-size=1200,2000 "$url" \
    >"$work/dom.html" 2>/dev/null || true
  if [[ ! -s "$out" ]]; then
    echo "screenshot.sh: no screenshot written for $url" >&2
    return 1
  fi
  python3 "$here/check_page.py" "$out" "$work/dom.html" "$numbers" "$kind"
}

if [[ "${1:-}" == "--ejecta" ]]; then
  bin="${2:?--ejecta needs the ejecta binary}"
  shots="$(realpath "$here/../../data_synthetic/default/shot.toml")"
  outdir="${3:-$work/screenshots}"
  mkdir -p "$outdir"
  "$bin" analyse "$shots" --out "$work/shot" --report -q >/dev/null

  mkdir -p "$work/batch/bad"
  printf 'name = "bad"\n[frames]\nsource = "nowhere"\n' >"$work/batch/bad/shot.toml"
  cat >"$work/batch/batch.toml" <<EOF
[[shot]]
path = "$shots"
[[shot]]
path = "$shots"
[shot.override]
name = "default_again"
[[shot]]
path = "bad/shot.toml"
EOF
  rc=0
  "$bin" batch "$work/batch/batch.toml" --out "$work/batch/out" --report -q -j 1 >/dev/null || rc=$?
  [[ "$rc" == 3 ]] || { echo "screenshot.sh: batch exited $rc, expected 3 (one failed shot)" >&2; exit 1; }

  python3 "$here/check_page.py" --dumps "$work/particles"
  "$bin" particles "$work/particles/a.dump" "$work/particles/b.dump" --bed-height-mm 70 \
    --dt-s 1e-4 --out "$work/particles/out" --report >/dev/null

  check_page "$work/shot/report.html" "$outdir/shot.png" "$work/shot/results.json" shot
  check_page "$work/batch/out/report.html" "$outdir/batch.png" "$work/batch/out/summary.json" batch
  check_page "$work/particles/out/report.html" "$outdir/simulation.png" \
    "$work/particles/out/curtain.json" curtain
  exit 0
fi

report="${1:?usage: screenshot.sh [--install] REPORT.html [OUT.png] | --ejecta BIN [OUTDIR]}"
check_page "$report" "${2:-$(mktemp -d)/report.png}"
