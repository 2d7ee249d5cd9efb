"""simulate writes the command line's curtain.json: the same library call, field for field."""

import json

import pytest

import ejecta
from conftest import run_cli

# Wall-clock measurements, which differ from run to run.
TIMING_KEYS = {"wall_s", "particle_steps_per_s"}


def without_timing(value):
    if isinstance(value, dict):
        return {k: without_timing(v) for k, v in value.items() if k not in TIMING_KEYS}
    if isinstance(value, list):
        return [without_timing(v) for v in value]
    return value


def curtain(path, out_dir):
    """curtain.json with OUT's own path (the crater's source snapshot) written as OUT."""
    text = (path / "curtain.json").read_text().replace(str(out_dir), "OUT")
    return without_timing(json.loads(text))


@pytest.mark.parametrize("scene", ["scenes/dem/sphere_on_wall.toml", "scenes/paper_scaled.toml"])
def test_simulate_writes_the_clis_curtain_json(root, cli, tmp_path, monkeypatch, scene):
    cli_out, py_out = tmp_path / "cli", tmp_path / "python"
    run_cli(cli, "simulate", scene, "--out", cli_out, "--progress-every", 0)
    # The same relative scene path as the command line's, so that made_from names the same file.
    monkeypatch.chdir(root)
    result = ejecta.simulate(scene, py_out)
    assert result["status"] == "ok"
    expected, got = curtain(cli_out, cli_out), curtain(py_out, py_out)
    assert got["times"], "no snapshot analysed"
    assert got == expected
    assert without_timing(result["curtain"]) == \
        json.loads(json.dumps(without_timing(json.load(open(result["curtain_json"])))))
    assert (py_out / "curtain.csv").read_text() == (cli_out / "curtain.csv").read_text()
