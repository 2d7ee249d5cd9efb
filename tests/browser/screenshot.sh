#!/usr/bin/env bash
# Loads a report in headless Chromium from a local file and checks the screenshot is not blank.
#   tests/browser/screenshot.sh REPORT.html [OUT.png]
#   tests/browser/screenshot.sh --ejecta BIN [OUT.png]   analyses data_synthetic/default with
#                                                        `BIN analyse --report` first (ctest)
# With --install, installs Debian's `chromium` when missing (large: ~100 MB). Exit 0 on success,
# 1 when the page renders blank or the screenshot is missing, 77 (skip) when chromium is absent.
set -euo pipefail

install=0
if [[ "${1:-}" == "--install" ]]; then install=1; shift; fi
if [[ "${1:-}" == "--ejecta" ]]; then
  work="$(mktemp -d)"
  "${2:?--ejecta needs the ejecta binary}" analyse "$(dirname "$0")/../../data_synthetic/default/shot.toml" \
    --out "$work/shot" --report -q >/dev/null
  shift 2
  set -- "$work/shot/report.html" "$@"
fi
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
# Not blank: decode the PNG (python3's zlib; 8-bit RGB/RGBA as Chromium writes) and require
# more than one distinct colour and more than 1% of pixels differing from the first one.
python3 - "$out" <<'PY'
import struct, sys, zlib
data = open(sys.argv[1], "rb").read()
assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
pos, idat, w = 8, b"", 0
while pos < len(data):
    n, kind = struct.unpack(">I4s", data[pos:pos + 8])
    body = data[pos + 8:pos + 8 + n]
    if kind == b"IHDR":
        w, h, depth, ctype = struct.unpack(">IIBB", body[:10])
    elif kind == b"IDAT":
        idat += body
    pos += 12 + n
raw = zlib.decompress(idat)
bpp = {2: 3, 6: 4}.get(ctype, 1)
stride = w * bpp + 1
prev = bytearray(w * bpp)
rows_differ, first = 0, None
for y in range(h):
    f, line = raw[y * stride], bytearray(raw[y * stride + 1:(y + 1) * stride])
    for i in range(len(line)):  # undo the PNG row filters
        a = line[i - bpp] if i >= bpp else 0
        b = prev[i]
        c = prev[i - bpp] if i >= bpp else 0
        if f == 1: line[i] = (line[i] + a) & 255
        elif f == 2: line[i] = (line[i] + b) & 255
        elif f == 3: line[i] = (line[i] + (a + b) // 2) & 255
        elif f == 4:
            p = a + b - c; pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
            line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
    prev = line
    if first is None: first = bytes(line[:bpp])
    if any(bytes(line[i:i + bpp]) != first for i in range(0, len(line), bpp * 8)): rows_differ += 1
if rows_differ < 0.01 * h:
    sys.exit(f"screenshot.sh: blank screenshot ({rows_differ} of {h} rows differ)")
print(f"screenshot.sh: {sys.argv[1]} {w}x{h}, {rows_differ} rows with content")
PY
