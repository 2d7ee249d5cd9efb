"""Shared fixtures: the repository's root, the command line built beside the module, and runs
of it whose results.json the module's numbers are compared with."""

import json
import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="package")
def root():
    return ROOT


@pytest.fixture(scope="package")
def cli():
    """The `ejecta` executable: $EJECTA_CLI (ctest sets it), else build/ejecta."""
    path = pathlib.Path(os.environ.get("EJECTA_CLI", ROOT / "build" / "ejecta"))
    if not path.is_file():
        pytest.fail(f"the ejecta executable is not built: {path}")
    return path


def run_cli(cli, *args, check=True):
    """Runs the command line from the repository's root; returns the CompletedProcess."""
    done = subprocess.run([str(cli), *map(str, args)], cwd=ROOT, capture_output=True, text=True)
    if check and done.returncode != 0:
        raise AssertionError(f"ejecta {' '.join(map(str, args))}: exit {done.returncode}\n"
                             f"{done.stderr}")
    return done


def cli_results(cli, shot_toml, out):
    """results.json of `ejecta analyse SHOT --out OUT -q`, as a dict."""
    run_cli(cli, "analyse", shot_toml, "--out", out, "-q")
    with open(pathlib.Path(out) / "results.json") as f:
        return json.load(f)


@pytest.fixture(scope="package")
def default_cli_results(cli, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli_default")
    return cli_results(cli, ROOT / "data_synthetic/default/shot.toml", out)


@pytest.fixture(scope="package")
def rendered_shot(cli, tmp_path_factory):
    """scenes/synthetic/noisy_blurred.toml rendered by the command line, and its results.json."""
    out = tmp_path_factory.mktemp("rendered")
    run_cli(cli, "render", ROOT / "scenes/synthetic/noisy_blurred.toml", "--out", out)
    results = cli_results(cli, out / "shot.toml", tmp_path_factory.mktemp("rendered_results"))
    return out, results
