#!/usr/bin/env python3
"""Writes the seed corpus of fuzz/cine_fuzz.cpp: tiny synthetic .cine files built from the public
layout (the same construction as tests/cine_test.cpp's Synthetic builder). No camera data.

Each seed: CINEFILEHEADER (44) + BITMAPINFOHEADER (40) + SETUP (Mark "ST", Length) + a 1002
time-stamp block (+ a 1003 exposure block) + 64-bit image offsets + per image an 8-byte annotation
and the pixels. Pixel (x, y) of frame f = (100 f + 10 y + x + 7 x y) masked to the bit depth.
"""
import os
import struct
import sys


def build(width, height, frames, bits, setup_length, rate=1000, real_bpp=12, decimation=None):
    packed = bits == 10
    pixels = width * height
    image_bytes = (pixels * 10 + 7) // 8 if packed else pixels * (bits // 8)
    off_setup = 84
    off_tags = off_setup + setup_length
    tags = bytearray()
    stamps = bytearray()
    for f in range(frames):
        ticks = (1000 << 32) + int((0.25 + f / rate) * 2**32)
        stamps += struct.pack('<II', ticks & 0xFFFFFFFF, ticks >> 32)
    tags += struct.pack('<IHH', 8 + len(stamps), 1002, 0) + stamps
    tags += struct.pack('<IHH', 8 + 4 * frames, 1003, 0) + b'\x10\x00\x00\x00' * frames
    off_offsets = off_tags + len(tags)
    off_images = off_offsets + 8 * frames
    hdr = struct.pack('<2sHHHiIiIIIIII', b'CI', 44, 0, 1, 0, frames, -3, frames, 44, off_setup,
                      off_offsets, 0, 1000)
    bih = struct.pack('<IiiHHIIiiII', 40, width, height, 1, 16 if packed else bits,
                      256 if packed else 0, image_bytes, 0, 0, 0,
                      1024 if packed else 1 << (8 if bits == 8 else real_bpp))
    setup = bytearray(setup_length)
    setup[140:142] = b'ST'
    struct.pack_into('<H', setup, 142, setup_length)
    struct.pack_into('<I', setup, 768, rate)
    struct.pack_into('<I', setup, 896, 10 if packed else (8 if bits == 8 else real_bpp))
    if decimation is not None and setup_length >= 10392:
        struct.pack_into('<f', setup, 10388, decimation)
    out = bytearray(hdr + bih + setup + tags)
    images = bytearray()
    for f in range(frames):
        out += struct.pack('<Q', off_images + f * (8 + image_bytes))
        mask = 255 if bits == 8 else 1023 if packed else 4095
        code = lambda x, y: (100 * f + 10 * y + x + 7 * x * y) & mask
        images += struct.pack('<II', 8, image_bytes)
        if packed:
            acc, nbits, px = 0, 0, bytearray()
            for k in range(pixels):
                acc = (acc << 10) | code(k % width, k // width)
                nbits += 10
                while nbits >= 8:
                    nbits -= 8
                    px.append((acc >> nbits) & 0xFF)
            if nbits:
                px.append((acc << (8 - nbits)) & 0xFF)
            images += px
        else:
            for y in reversed(range(height)):  # bottom-up
                for x in range(width):
                    images += struct.pack('<B' if bits == 8 else '<H', code(x, y))
    return bytes(out + images)


def write_regressions(dest):
    """Tiny broken files for tests/data/cine/ (every one must be refused with InputError)."""
    os.makedirs(dest, exist_ok=True)
    base = bytearray(build(5, 3, 2, 16, 1600))
    off_offsets = struct.unpack_from('<I', base, 32)[0]
    cases = {}
    b = bytearray(base); struct.pack_into('<I', b, 20, 1000000000)        # ImageCount 1e9
    cases['billion_frames.cine'] = b
    b = bytearray(base); struct.pack_into('<Q', b, off_offsets + 8, 1 << 40)  # offset past EOF
    cases['offset_past_eof.cine'] = b
    cases['truncated_image.cine'] = base[:-15]                              # last image cut
    b = bytearray(base); struct.pack_into('<ii', b, 48, 1000000, 1000000)  # 1e6 x 1e6 pixels
    cases['absurd_size.cine'] = b
    for name, data in cases.items():
        with open(os.path.join(dest, name), 'wb') as f:
            f.write(data)


def main(dest):
    os.makedirs(dest, exist_ok=True)
    seeds = {
        'plain16.cine': build(5, 3, 2, 16, 1600),
        'plain8.cine': build(7, 3, 2, 8, 1600),
        'packed10.cine': build(7, 3, 2, 10, 1600),
        'legacy14.cine': build(4, 4, 3, 16, 5692, real_bpp=14),
        'decimated.cine': build(4, 2, 2, 16, 10412, rate=90000, decimation=10.0),
    }
    for name, data in seeds.items():
        with open(os.path.join(dest, name), 'wb') as f:
            f.write(data)


if __name__ == '__main__':
    # make_cine_seeds.py [DIR]                 seeds (default fuzz/corpus/cine)
    # make_cine_seeds.py --regressions DIR     the crafted broken files of tests/data/cine
    if len(sys.argv) > 2 and sys.argv[1] == '--regressions':
        write_regressions(sys.argv[2])
    else:
        main(sys.argv[1] if len(sys.argv) > 1 else
             os.path.join(os.path.dirname(__file__), 'corpus', 'cine'))
