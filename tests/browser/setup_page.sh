#!/usr/bin/env bash
# The check page of `ejecta setup --html` in headless Chromium: the page is made from the shipped
# synthetic shot's frames, loaded from its file with "#selftest" (src/io/setup_page.js then drags the
# first line 10 px down with pointer events and reports in the title), and the title must say
# that the frame was decoded at its size and drawn (at least 5 % of the canvas lit), that the line
# moved 10 px, and that the shot.toml text changed.
#   tests/browser/setup_page.sh EJECTA_BIN
# Exit 0 on success, 1 on a failed check, 77 (skip) when chromium is absent.
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
bin="${1:?usage: setup_page.sh EJECTA_BIN}"
chromium_bin="$(command -v chromium || command -v chromium-browser || true)"
if [[ -z "$chromium_bin" ]]; then
  echo "setup_page.sh: chromium not installed; skipped" >&2
  exit 77
fi
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

"$bin" setup "$here/../../data_synthetic/default/frames" --mm-per-px 1.27 --interval-ms 2 \
  --first-ms 30 --crater-mm 200 --out "$work/shot.toml" --html "$work/check.html" >/dev/null
timeout 60 "$chromium_bin" --headless --no-sandbox --disable-gpu --disable-background-networking \
  --disable-component-update --disable-sync --no-first-run --user-data-dir="$work/profile" \
  --virtual-time-budget=10000 --dump-dom "file://$work/check.html#selftest" \
  >"$work/dom.html" 2>/dev/null || true
title="$(grep -o '<title>[^<]*</title>' "$work/dom.html" || true)"
echo "setup_page.sh: $title"
pattern='\[check page: frame 352x130 drawn, ([0-9]+) % lit, line moved 10 px, toml changed yes\]'
if [[ ! "$title" =~ $pattern ]]; then
  echo "setup_page.sh: the page did not pass its self-test" >&2
  exit 1
fi
if (( BASH_REMATCH[1] < 5 )); then
  echo "setup_page.sh: the canvas is nearly black (${BASH_REMATCH[1]} % lit)" >&2
  exit 1
fi
