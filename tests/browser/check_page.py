#!/usr/bin/env python3
"""Checks of a report page loaded in headless Chromium (screenshot.sh), standard library only.

  check_page.py SHOT.png DOM.html [RESULT.json KIND]
      the screenshot is not blank (more than 1% of rows hold a second colour); the DOM's title
      ends with the page script's "[images N, broken M]" with N >= 1 and M = 0; with RESULT.json
      (KIND shot: results.json, batch: summary.json, curtain: curtain.json) the page's text holds
      the first theta_c there, formatted as the page formats it (4 decimals).
  check_page.py --dumps DIR
      writes DIR/a.dump and DIR/b.dump: LIGGGHTS dumps (steps 400, 800) of ~10k grains on a ring
      in the 83-120 mm band whose counts per box (512) follow a Gaussian spectrum of width
      theta_c = 0.08 and 0.06 rad (the same construction as tests/report_test.cpp).
"""
import json
import math
import os
import random
import re
import struct
import sys
import zlib


def fail(message):
    sys.exit("screenshot.sh: " + message)


def write_dumps(folder):
    os.makedirs(folder, exist_ok=True)
    for name, step, theta, seed in (("a.dump", 400, 0.08, 1), ("b.dump", 800, 0.06, 2)):
        rng = random.Random(seed)
        terms = [(n, 0.05 * math.exp(-(theta * n / (2 * math.pi)) ** 2 / 2),
                  rng.uniform(0, 2 * math.pi)) for n in range(1, 200)]
        atoms = []
        for j in range(512):
            phi = -math.pi + (j + 0.5) * 2 * math.pi / 512
            count = max(0, round(20 * (1 + sum(a * math.cos(n * phi + p) for n, a, p in terms))))
            for _ in range(count):
                q = -math.pi + (j + 0.1 + 0.8 * rng.random()) * 2 * math.pi / 512
                atoms.append("%d 1 %.6f %.6f 0.1 %.4f %.4f 1.0 0.001" % (
                    len(atoms) + 1, 0.05 * math.cos(q), 0.05 * math.sin(q),
                    3 * math.cos(q), 3 * math.sin(q)))
        with open(os.path.join(folder, name), "w") as f:
            f.write("ITEM: TIMESTEP\n%d\nITEM: NUMBER OF ATOMS\n%d\n" % (step, len(atoms)))
            f.write("ITEM: BOX BOUNDS ff ff ff\n-0.2 0.2\n-0.2 0.2\n0 0.3\n")
            f.write("ITEM: ATOMS id type x y z vx vy vz radius\n" + "\n".join(atoms) + "\n")


def rows_with_content(png_path, enough):
    """Rows holding a second colour, counted from the top until `enough` are found."""
    data = open(png_path, "rb").read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        fail(png_path + ": not a PNG")
    pos, idat = 8, b""
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            w, h, _depth, ctype = struct.unpack(">IIBB", body[:10])
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw = zlib.decompress(idat)
    bpp = {2: 3, 6: 4}.get(ctype, 1)  # 8-bit RGB/RGBA as Chromium writes them
    stride = w * bpp + 1
    prev = bytearray(w * bpp)
    differ, first = 0, None
    for y in range(h):
        f, line = raw[y * stride], bytearray(raw[y * stride + 1:(y + 1) * stride])
        for i in range(len(line)):  # undo the PNG row filters
            a = line[i - bpp] if i >= bpp else 0
            b = prev[i]
            c = prev[i - bpp] if i >= bpp else 0
            if f == 1:
                line[i] = (line[i] + a) & 255
            elif f == 2:
                line[i] = (line[i] + b) & 255
            elif f == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        prev = line
        if first is None:
            first = bytes(line[:bpp])
        if any(bytes(line[i:i + bpp]) != first for i in range(0, len(line), bpp * 8)):
            differ += 1
            if differ >= enough(h):
                break
    return w, h, differ


def first_theta(path, kind):
    j = json.load(open(path))
    if kind == "shot":
        values = [w.get("theta_rad") for line in j["lines"] for w in line["windows"]
                  if w.get("status") == "ok"]
    elif kind == "batch":
        values = [r.get("theta_mean_rad") for r in j["rows"]]
    else:
        values = [t.get("theta_rad") for t in j["times"]]
    values = [v for v in values if isinstance(v, (int, float))]
    if not values:
        fail(path + ": no theta_c to look for")
    return "%.4f" % values[0]


def main(argv):
    if argv[1] == "--dumps":
        write_dumps(argv[2])
        return
    png, dom = argv[1], argv[2]
    # Not blank: at least 1% of the rows (the page's top ones suffice: pure-Python decoding).
    w, h, differ = rows_with_content(png, lambda rows: math.ceil(0.01 * rows))
    if differ < 0.01 * h:
        fail("%s: blank screenshot (%d of %d rows differ)" % (png, differ, h))
    text = open(dom, encoding="utf-8", errors="replace").read()
    m = re.search(r"<title>[^<]*\[images (\d+), broken (\d+)\]</title>", text)
    if not m:
        fail(dom + ": the page's image check did not run (no [images N, broken M] in the title)")
    images, broken = int(m.group(1)), int(m.group(2))
    if images < 1 or broken:
        fail("%s: %d images, %d broken" % (dom, images, broken))
    if len(argv) > 4 and argv[3]:
        number = first_theta(argv[3], argv[4])
        if number not in re.sub(r'src="data:[^"]*"', "", text):
            fail("%s: theta_c %s of %s not on the page" % (dom, number, argv[3]))
    print("screenshot.sh: %s %dx%d, not blank, %d images, none broken" % (png, w, h, images))


if __name__ == "__main__":
    main(sys.argv)
