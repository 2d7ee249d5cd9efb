#!/usr/bin/env python3
"""theta_c against t/tau from a rendered shot, with matplotlib (Debian: python3-matplotlib).

Renders an analytic scene in memory (its frames never touch the disk), analyses them with
ejecta.analyse_frames and plots every window's theta_c with its error bar against t/tau, with
the scene's known theta_c. Run from the repository's root after tools/demo:

    PYTHONPATH=build/python /usr/bin/python3 python/examples/theta_vs_time.py \\
        scenes/synthetic/noisy_blurred.toml --out results/theta_vs_time.png
"""

import argparse
import math

import matplotlib

matplotlib.use("Agg")  # a file, no display needed
import matplotlib.pyplot as plt  # noqa: E402

import ejecta  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scene", nargs="?", default="scenes/synthetic/default.toml",
                        help="an analytic scene (scenes/synthetic/*.toml)")
    parser.add_argument("--out", default="results/theta_vs_time.png", help="the figure (PNG)")
    args = parser.parse_args()

    shot = ejecta.render(args.scene)
    result = shot.analyse()
    w = result.windows
    ok = w["status"] == "ok"

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.errorbar(w["t_over_tau"][ok], w["theta_rad"][ok], yerr=w["theta_err_rad"][ok], fmt="o",
                capsize=3, label="measured (ok windows)")
    truth = shot.truth.get("theta_c_rad")
    if truth is not None and math.isfinite(truth):
        ax.axhline(truth, color="k", linestyle="--", label=f"scene's theta_c = {truth:g} rad")
    ax.set_xlabel("t / tau")
    ax.set_ylabel("theta_c (rad)")
    ax.set_title(f"{result.shot}: theta_c against t/tau")
    ax.legend()
    fig.tight_layout()
    import os
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print(result)
    print(f"figure: {args.out}")


if __name__ == "__main__":
    main()
