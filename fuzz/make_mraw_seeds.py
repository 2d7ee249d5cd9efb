#!/usr/bin/env python3
"""Writes the seed corpus of fuzz/mraw_fuzz.cpp: tiny synthetic Photron recordings built from the
layout in include/ejecta/stages/mraw.hpp (the same construction as tests/mraw_test.cpp's). No camera data.

Each seed: a 16-bit little-endian header length, the header (.cihx XML or .cih text), then the
frames. Pixel (x, y) of frame f = (300 f + 37 y + 11 x + 5 x y) masked to the effective bits.
"""
import os
import struct
import sys


def code(f, x, y, bits):
    return (300 * f + 37 * y + 11 * x + 5 * x * y) & ((1 << bits) - 1)


def cihx(w, h, frames, bit, depth, side):
    xml = ("<?xml version='1.0' encoding='UTF-8'?>\r\n<cih>\r\n"
           "<imageFileInfo><fileFormat>Mraw</fileFormat></imageFileInfo>\r\n"
           f"<imageDataInfo><resolution><width>{w}</width><height>{h}</height></resolution>"
           f"<colorInfo><type>Mono</type><bit>{bit}</bit></colorInfo><effectiveBit><depth>{depth}"
           f"</depth><side>{side}</side></effectiveBit></imageDataInfo>\r\n"
           f"<frameInfo><recordedFrame>100</recordedFrame><totalFrame>{frames}</totalFrame>"
           "<startFrame>-2</startFrame><skipFrame>3</skipFrame></frameInfo>\r\n"
           "<recordInfo><recordRate>20000</recordRate><shutterSpeed>50000</shutterSpeed>"
           "</recordInfo>\r\n<deviceInfo><deviceName>FASTCAM Mini type 100K-M-16GB</deviceName>"
           "</deviceInfo>\r\n</cih>\r\n")
    return b"!!! This file can not be edited. !!!" + bytes(8) + b"CIHX" + bytes(4) + xml.encode()


def cih(w, h, frames, bit, depth, side):
    text = ("#Camera Information Header\r\nCamera Type : FASTCAM Mini type 100K-M-16GB\r\n"
            f"Record Rate(fps) : 20000\r\nShutter Speed(s) : 1/50000\r\nTotal Frame : {frames}\r\n"
            f"Start Frame : 0\r\nImage Width : {w}\r\nImage Height : {h}\r\nColor Type : Mono\r\n"
            f"Color Bit : {bit}\r\nFile Format : MRaw\r\nEffectiveBit Depth : {depth}\r\n"
            f"EffectiveBit Side : {side}\r\nEND\r\n")
    return text.encode()


def pixels(w, h, frames, bit, depth, side):
    out = bytearray()
    for f in range(frames):
        px = [code(f, x, y, depth) for y in range(h) for x in range(w)]
        if bit == 8:
            out += bytes(px)
        elif bit == 16:
            shift = 16 - depth if side == "Higher" else 0
            for v in px:
                out += struct.pack('<H', v << shift)
        else:
            for a, b in zip(px[0::2], px[1::2]):
                out += bytes([a >> 4, ((a & 0x0F) << 4) | (b >> 8), b & 0xFF])
    return out


def seed(header, data):
    return struct.pack('<H', len(header)) + header + data


def main(out_dir):
    os.makedirs(out_dir, exist_ok=True)
    specs = {
        'cihx16.bin': (cihx, 6, 4, 3, 16, 12, 'Lower'),
        'cihx16_high.bin': (cihx, 5, 3, 2, 16, 10, 'Higher'),
        'cihx12_packed.bin': (cihx, 6, 4, 3, 12, 12, 'Lower'),
        'cih8.bin': (cih, 7, 3, 2, 8, 8, 'Lower'),
        'cih16.bin': (cih, 4, 4, 2, 16, 12, 'Lower'),
    }
    for name, (kind, w, h, frames, bit, depth, side) in specs.items():
        with open(os.path.join(out_dir, name), 'wb') as f:
            f.write(seed(kind(w, h, frames, bit, depth, side), pixels(w, h, frames, bit, depth, side)))


if __name__ == '__main__':
    main(sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), 'corpus', 'mraw'))
