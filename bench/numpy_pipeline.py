#!/usr/bin/python3
"""The paper's measurement written plainly with numpy and scipy, for bench/process_floor.sh.

    /usr/bin/python3 bench/numpy_pipeline.py SHOT_DIR > theta.csv

SHOT_DIR is what `ejecta render scenes/bench/analysis_480x300.toml --out DIR` writes (an
orthographic shot with one horizontal line and frames/*.png). Per frame: the silhouette on the
line's row (3 rows averaged, the outer 5 % of each side as background, the curtain's level the
median of what rises halfway to the peak, the threshold halfway to that level, edges interpolated), the line sampled by cubic splines, each sample's arc
length s = R asin(x / R), the profile resampled to even s by a natural cubic spline, and its FFT
power. Per window of frames: the spectra averaged, the mean over n = 49..64 subtracted, A exp(-B k^2)
fitted by least squares over n = 10..48 from the log-linear seed, theta_c = sqrt(B) / r. The same
steps as `ejecta analyse` with fit = "least_squares" and no blur correction (docs/method.md 3-7).
"""
import math
import sys
import tomllib
from pathlib import Path

import numpy as np
from PIL import Image
from scipy.interpolate import CubicSpline
from scipy.ndimage import map_coordinates
from scipy.optimize import curve_fit


def silhouette(image, row, mm_per_px):
    """Axis column and radius (mm) from the curtain's edges on the line's row, or None."""
    profile = image[row - 1:row + 2].mean(axis=0)
    edge = max(2, round(0.05 * profile.size))
    background = np.median(np.concatenate([profile[:edge], profile[-edge:]]))
    peak = profile.max()
    level = np.median(profile[profile > 0.5 * (background + peak)])
    threshold = 0.5 * (background + level)
    above = np.nonzero(profile >= threshold)[0]
    if above.size == 0 or above[0] == 0 or above[-1] == profile.size - 1:
        return None
    a, b = above[0], above[-1]
    left = a - 1 + (threshold - profile[a - 1]) / (profile[a] - profile[a - 1])
    right = b + (profile[b] - threshold) / (profile[b] - profile[b + 1])
    return 0.5 * (left + right), 0.5 * (right - left) * mm_per_px


def frame_power(image, line, mm_per_px, impact_row):
    """The line's power spectrum in even arc length, its period L and r (mm), or None."""
    (u0, v0), (u1, v1), n = line["from_px"], line["to_px"], line["samples"]
    found = silhouette(image, int(round(v0)), mm_per_px)
    if found is None:
        return None
    axis, radius = found
    u = np.linspace(u0, u1, n)
    v = np.linspace(v0, v1, n)
    values = map_coordinates(image, [v, u], order=3, mode="nearest")
    x = (u - axis) * mm_per_px
    if np.any(np.abs(x) >= 0.999 * radius):
        return None  # at the limb
    s = radius * np.arcsin(x / radius)
    even = np.linspace(s[0], s[-1], n)
    resampled = CubicSpline(s, values, bc_type="natural")(even)
    period = n * (even[1] - even[0])
    height = (impact_row - v0) * mm_per_px
    return np.abs(np.fft.rfft(resampled)) ** 2, period, math.hypot(radius, height)


def gaussian(k, a, b):
    return a * np.exp(-b * k * k)


def fit_window(spectra):
    power = np.mean([p for p, _, _ in spectra], axis=0)
    period = np.mean([l for _, l, _ in spectra])
    r = np.mean([r for _, _, r in spectra])
    k = np.arange(power.size) / period
    power = power - power[49:65].mean()
    kf, pf = k[10:49], power[10:49]
    positive = pf > 0
    if positive.sum() < 2:
        return None
    slope, intercept = np.polyfit(kf[positive] ** 2, np.log(pf[positive]), 1)
    try:
        (a, b), cov = curve_fit(gaussian, kf, pf, p0=(math.exp(intercept), max(-slope, 1e-6)))
    except RuntimeError:
        return None
    if not b > 0:
        return None
    lam = math.sqrt(b)
    return lam / r, math.sqrt(cov[1, 1]) / (2 * lam) / r


def main(shot_dir):
    shot = tomllib.loads((shot_dir / "shot.toml").read_text())
    mm_per_px = shot["camera"]["mm_per_px"]
    impact_row = shot["camera"]["impact_px"][1]
    line = shot["lines"][0]
    first_ms, interval_ms = shot["frames"]["first_ms"], shot["frames"]["interval_ms"]
    window_ms = shot["analysis"]["window_ms"]
    frames = sorted((shot_dir / shot["frames"]["source"]).glob("*.png"))
    windows = {}
    for i, path in enumerate(frames):
        image = np.asarray(Image.open(path), dtype=np.float32)
        t = first_ms + i * interval_ms
        window = int(math.floor((t - first_ms) / window_ms + 1e-9))
        result = frame_power(image, line, mm_per_px, impact_row)
        windows.setdefault(window, []).append((t, result))
    print("t_ms,theta_rad,theta_err_rad")
    for window in sorted(windows):
        times = [t for t, _ in windows[window]]
        spectra = [r for _, r in windows[window] if r is not None]
        fit = fit_window(spectra) if 2 * len(spectra) >= len(times) else None
        theta = f"{fit[0]:.6g},{fit[1]:.6g}" if fit else ","
        print(f"{np.median(times):.6g},{theta}")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
