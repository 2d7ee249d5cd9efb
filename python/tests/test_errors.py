"""Bad input raises ejecta.InputError (a ValueError) with the command line's one-line message."""

import shutil

import numpy as np
import pytest

import ejecta
from conftest import run_cli


def cli_message(cli, *args):
    done = run_cli(cli, *args, check=False)
    assert done.returncode == 2
    line = done.stderr.strip().splitlines()[-1]
    prefix = f"ejecta {args[0]}: "
    assert line.startswith(prefix)
    return line[len(prefix):]


@pytest.fixture
def typo_shot(root, tmp_path):
    folder = tmp_path / "typo"
    shutil.copytree(root / "data_synthetic/default", folder)
    toml = folder / "shot.toml"
    toml.write_text(toml.read_text().replace("mm_per_px", "mm_per_pz"))
    return toml


def test_input_error_is_a_value_error():
    assert issubclass(ejecta.InputError, ValueError)


def test_a_mistyped_key_gives_the_cli_message(cli, typo_shot):
    expected = cli_message(cli, "analyse", typo_shot, "--out", typo_shot.parent / "out", "-q")
    assert "mm_per_pz: unknown key (did you mean mm_per_px?)" in expected
    with pytest.raises(ejecta.InputError) as e:
        ejecta.analyse(typo_shot)
    assert str(e.value) == expected


def test_a_missing_shot_gives_the_cli_message(cli, tmp_path):
    missing = tmp_path / "nope.toml"
    expected = cli_message(cli, "analyse", missing, "--out", tmp_path / "out", "-q")
    with pytest.raises(ejecta.InputError) as e:
        ejecta.analyse(missing)
    assert str(e.value) == expected


def test_keyword_tables_go_through_the_shot_reader(root):
    stack = ejecta.open(root / "data_synthetic/default/frames")[:5]
    base = dict(interval_ms=2.0, first_ms=30.0, target={"crater_diameter_mm": 200.0},
                lines=[{"from_px": [112.0, 55.0], "to_px": [239.0, 55.0]}])
    with pytest.raises(ejecta.InputError) as e:
        ejecta.analyse_frames(stack, camera={"mm_per_pz": 1.27, "impact_px": [175.5, 118.0]}, **base)
    assert str(e.value) == ("analyse_frames: [camera].mm_per_pz: unknown key "
                            "(did you mean mm_per_px?)")
    with pytest.raises(ejecta.InputError) as e:
        ejecta.analyse_frames(stack, camera={"mm_per_px": "big", "impact_px": [175.5, 118.0]},
                              **base)
    assert str(e.value).startswith("analyse_frames: [camera].mm_per_px: expected a number")
    with pytest.raises(ejecta.InputError, match=r"\[camera\]\.mm_per_px: cannot be given as a Python object"):
        ejecta.analyse_frames(stack, camera={"mm_per_px": object()}, **base)


def test_bad_frames_name_the_frame(root):
    t = dict(interval_ms=2.0, first_ms=30.0, target={"crater_diameter_mm": 200.0},
             camera={"mm_per_px": 1.27, "impact_px": [175.5, 118.0]},
             lines=[{"from_px": [112.0, 55.0], "to_px": [239.0, 55.0]}])
    good = np.zeros((130, 352), np.uint16)
    with pytest.raises(ejecta.InputError, match=r"^frames\[1\]: 300x130 differs from frame 0's 352x130"):
        ejecta.analyse_frames([good, np.zeros((130, 300), np.uint16)], **t)
    with pytest.raises(ejecta.InputError, match=r"^frames: complex128 samples are not supported"):
        ejecta.analyse_frames(np.zeros((2, 130, 352), complex), **t)
    with pytest.raises(ejecta.InputError, match=r"^times_ms: 3 times for 2 frames"):
        ejecta.analyse_frames([good, good], times_ms=[1.0, 2.0, 3.0], **t)
    with pytest.raises(ejecta.InputError, match=r"^frames: no frames"):
        ejecta.analyse_frames(np.zeros((0, 130, 352), np.uint16), **t)


def test_open_of_a_missing_source_gives_the_cli_message(cli, tmp_path):
    missing = tmp_path / "frames"
    expected = cli_message(cli, "info", missing)
    with pytest.raises(ejecta.InputError) as e:
        ejecta.open(missing)
    assert str(e.value) == expected
