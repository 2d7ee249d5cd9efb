#!/usr/bin/env bash
# Loads a report in headless Chromium from a local file and checks the screenshot is not blank.
#   tests/browser/screenshot.sh REPORT.html [OUT.png]
# With --install, installs Debian's `chromium` when missing (large: ~100 MB). Exit 0 on success,
# 1 when the page renders blank or the screenshot is missing, 77 (skip) when chromium is absent.
set -euo pipefail

install=0
if [[ "${1:-}" == "--install" ]]; then install=1; shift; fi
report="${1:?usage: screenshot.sh [--install] REPORT.html [OUT.png]}"
out="${2:-$(mktemp -d)/report.png}"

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

profile="$(mktemp -d)"
trap 'rm -rf "$profile"' EXIT
url="file://$(realpath "$report")"
timeout 60 "$chromium_bin" --headless --no-sandbox --disable-gpu --disable-background-networking \
  --disable-component-update --disable-sync --no-first-run --user-data-dir="$profile" \
  --hide-scrollbars --screenshot="$out" --window-size=1200,2000 "$url" >/dev/null 2>&1 || true

if [[ ! -s "$out" ]]; then
  echo "screenshot.sh: no screenshot written for $url" >&2
  exit 1
fi
# Not blank: the picture has more than one grey level (python3 + the PNG decoder of OpenCV if
# present, otherwise a size check: a blank 1200x2000 PNG compresses to a few kB).
if python3 -c "import cv2" 2>/dev/null; then
  python3 - "$out" <<'PY'
import sys, cv2
img = cv2.imread(sys.argv[1], cv2.IMREAD_GRAYSCALE)
if img is None or img.std() < 1.0:
    sys.exit("screenshot.sh: blank screenshot")
print(f"screenshot.sh: {sys.argv[1]} {img.shape[1]}x{img.shape[0]}, grey sd {img.std():.1f}")
PY
else
  size=$(stat -c %s "$out")
  if (( size < 20000 )); then echo "screenshot.sh: screenshot looks blank ($size bytes)" >&2; exit 1; fi
  echo "screenshot.sh: $out ($size bytes)"
fi
