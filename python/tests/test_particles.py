"""particles equals `ejecta particles`; simulate runs the DEM with a progress function."""

import json

import numpy as np
import pytest

import ejecta
from conftest import run_cli


def test_particles_equals_the_cli(root, cli, tmp_path):
    dump = root / "tests/data/particles/two_steps.dump.gz"
    run_cli(cli, "particles", dump, "--bed-height-mm", 90, "--dt-s", 1e-5, "--out", tmp_path)
    with open(tmp_path / "curtain.json") as f:
        expected = json.load(f)
    got = ejecta.particles(dump, bed_height_mm=90, dt_s=1e-5)
    assert json.dumps(got["times"], sort_keys=True) == json.dumps(expected["times"], sort_keys=True)


def test_particles_from_arrays_equal_the_dump(root):
    dump = root / "tests/data/particles/two_steps.dump"
    from_file = ejecta.particles(dump, bed_height_mm=90, dt_s=1e-5)
    # The same grains as arrays: parse the dump's text here (columns as its ITEM: ATOMS names).
    lines = open(dump).read().splitlines()
    snapshots, i = [], 0
    while i < len(lines):
        if lines[i].startswith("ITEM: TIMESTEP"):
            step = int(lines[i + 1])
            n = int(lines[i + 3])
            bounds = [list(map(float, lines[i + 5 + k].split()[:2])) for k in range(3)]
            cols = lines[i + 8].split()[2:]
            rows = np.array([list(map(float, l.split())) for l in lines[i + 9:i + 9 + n]])
            c = {name: rows[:, j] for j, name in enumerate(cols)}
            snap = {"positions": np.stack([c["x"], c["y"], c["z"]], axis=1),
                    "velocities": np.stack([c["vx"], c["vy"], c["vz"]], axis=1),
                    "box_lo": [b[0] for b in bounds], "box_hi": [b[1] for b in bounds],
                    "step": step}
            for key in ("type", "radius", "id"):
                if key in c:
                    snap[key] = c[key]
            snapshots.append(snap)
            i += 9 + n
        else:
            i += 1
    from_arrays = ejecta.particles(snapshots, bed_height_mm=90, dt_s=1e-5)
    keys = ("step", "t_ms", "particles", "theta_rad", "status")
    assert [[t[k] for k in keys] for t in from_arrays["times"]] == \
        [[t[k] for k in keys] for t in from_file["times"]]


def test_particles_rejects_an_unknown_option(root):
    with pytest.raises(ejecta.InputError, match="particles: bins_count: unknown option"):
        ejecta.particles(root / "tests/data/particles/two_steps.dump", bins_count=3)


def test_simulate_writes_snapshots_and_reports_progress(root, tmp_path):
    calls = []
    result = ejecta.simulate(root / "scenes/dem/sphere_on_wall.toml", tmp_path,
                             progress=calls.append, threads=1)
    assert result["status"] == "ok"
    assert len(result["snapshots"]) == 1
    assert (tmp_path / result["snapshots"][0]["file"]).exists() or \
        pytest.fail(f"no snapshot file: {result['snapshots']}")
    for c in calls:
        assert set(c) >= {"phase", "t_s", "end_s", "steps"}
