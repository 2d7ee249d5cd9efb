"""python/examples/theta_vs_time.py draws its figure (where matplotlib is installed)."""

import subprocess
import sys

import pytest


def test_theta_vs_time_example(root, tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "theta.png"
    done = subprocess.run([sys.executable, str(root / "python/examples/theta_vs_time.py"),
                           "scenes/synthetic/default.toml", "--out", str(out)],
                          cwd=root, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert out.stat().st_size > 10000 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
