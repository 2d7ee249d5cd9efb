#!/usr/bin/env python3
"""The pixel boxes of data/maps' crops, their [map] extents and the commands that cut them.

A crop holds every pixel `ejecta rays` reads or draws for its site (src/analysis/rays.cpp): the bounding
box of the outermost ring (5 rim radii) in the global map's pixels, widened like the crater map
figure (crop_figure: 8 % of the box's longer side + 3 px) and by 2 px for cubic sampling. Boxes of
a site's craters are joined. Pixel edges are multiples of 360 / W degrees, exact in binary, so the
extents below are exact. Standard library only.

    python3 data/maps/crop_boxes.py        prints, per crop, the extent keys and the command
"""
import math

# map file (as published), width, height, body radius (km), [(crater, lat, lon, rim radius km)],
# the crop's name
MAPS = [
    ("moon-lroc-4k.jpg", 4096, 2048, 1737.4,
     [("Tycho", -43.31, -11.36, 42.5), ("Copernicus", 9.62, -20.08, 48.0)],
     "moon_lroc_tycho_copernicus.png"),
    ("mercury_mdis_enhanced_color_4k.jpg", 4096, 2048, 2439.4,
     [("Debussy", -33.9, 12.5, 40.0)], "mercury_mdis_debussy.png"),
    ("2k_mercury.jpg", 2048, 1024, 2439.4,
     [("Debussy", -33.9, 12.5, 40.0)], "mercury_sss_debussy.png"),
]
TO_RIM = 5.0     # [rings] to_rim of the shipped sites
AZIMUTHS = 512   # [rings] azimuths
CUBIC = 2        # pixels a cubic sample reads beyond its own


def destination(lat0, lon0, azimuth, delta):
    """The point at angular distance delta along the great circle leaving at azimuth (rad)."""
    s = math.sin(lat0) * math.cos(delta) + math.cos(lat0) * math.sin(delta) * math.cos(azimuth)
    lat = math.asin(max(-1.0, min(1.0, s)))
    lon = lon0 + math.atan2(math.sin(azimuth) * math.sin(delta) * math.cos(lat0),
                            math.cos(delta) - math.sin(lat0) * s)
    return lat, lon


def crater_box(width, height, radius_km, lat, lon, rim_km):
    xs, ys = [], []
    for j in range(AZIMUTHS):
        la, lo = destination(math.radians(lat), math.radians(lon), 2 * math.pi * j / AZIMUTHS,
                             TO_RIM * rim_km / radius_km)
        xs.append((math.degrees(lo) + 180.0) / 360.0 * width - 0.5)
        ys.append((90.0 - math.degrees(la)) / 180.0 * height - 0.5)
    margin = 0.08 * max(max(xs) - min(xs), max(ys) - min(ys)) + 3.0
    return (math.floor(min(xs) - margin) - CUBIC, math.ceil(max(xs) + margin) + CUBIC,
            math.floor(min(ys) - margin) - CUBIC, math.ceil(max(ys) + margin) + CUBIC)


for source, width, height, radius_km, craters, crop in MAPS:
    boxes = [crater_box(width, height, radius_km, lat, lon, rim) for _, lat, lon, rim in craters]
    x0, x1 = min(b[0] for b in boxes), max(b[1] for b in boxes)
    y0, y1 = min(b[2] for b in boxes), max(b[3] for b in boxes)
    lon_min, lon_max = -180 + x0 * 360 / width, -180 + (x1 + 1) * 360 / width
    lat_min, lat_max = 90 - (y1 + 1) * 180 / height, 90 - y0 * 180 / height
    print(f"{crop}: lon_min = {lon_min!r}, lon_max = {lon_max!r}, "
          f"lat_min = {lat_min!r}, lat_max = {lat_max!r}")
    print(f"  convert {source} -crop {x1 - x0 + 1}x{y1 - y0 + 1}+{x0}+{y0} +repage -strip "
          f"-define png:exclude-chunks=date,time PNG24:{crop}")
