"""analyse and analyse_frames give the command line's numbers, to the last digit it prints."""

import json
import threading
import tomllib

import numpy as np
import pytest

import ejecta


def printed(value):
    """The text the command line writes for a value (shortest round-trip digits)."""
    return json.dumps(value, sort_keys=True)


def assert_same_lines(result, cli_json):
    assert printed(result.json["lines"]) == printed(cli_json["lines"])
    assert result.json["tau_ms"] == cli_json["tau_ms"]


def shot_tables(path):
    with open(path, "rb") as f:
        tables = tomllib.load(f)
    del tables["frames"]["source"]
    return tables


def test_analyse_equals_cli_on_the_shipped_shot(root, default_cli_results):
    result = ejecta.analyse(root / "data_synthetic/default/shot.toml")
    cli = dict(default_cli_results)
    # Every field of results.json, its provenance of the files read too.
    assert printed(result.json) == printed(cli)
    assert any(r["status"] == "ok" for r in result.records())


def test_threads_do_not_change_the_results(root, default_cli_results):
    shot = root / "data_synthetic/default/shot.toml"
    one = ejecta.analyse(shot, threads=1)
    assert printed(ejecta.analyse(shot, threads=3).json) == printed(one.json)
    assert printed(one.json) == printed(dict(default_cli_results))
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="threads"):
            ejecta.analyse(shot, threads=bad)


def test_analyse_equals_cli_on_a_rendered_shot(rendered_shot):
    folder, cli = rendered_shot
    result = ejecta.analyse(folder / "shot.toml")
    assert printed(result.json) == printed(cli)


def test_render_writes_the_shot_the_command_line_writes(root, tmp_path, rendered_shot):
    folder, cli = rendered_shot
    summary = ejecta.render(root / "scenes/synthetic/noisy_blurred.toml", tmp_path)
    assert summary["frames"] == 15
    assert summary["truth"]["theta_c_rad"] == json.load(open(folder / "truth.json"))["theta_c_rad"]
    assert_same_lines(ejecta.analyse(summary["shot_toml"]), cli)


def test_analyse_frames_on_the_same_frames_as_an_array(root, default_cli_results):
    shot = root / "data_synthetic/default/shot.toml"
    frames = ejecta.open(root / "data_synthetic/default/frames")
    stack = frames[:]
    assert stack.shape == (30, 130, 352) and stack.dtype == np.uint16
    result = ejecta.analyse_frames(stack, shot=shot_tables(shot))
    assert_same_lines(result, default_cli_results)
    assert result.json["settings"]["frames"]["frames_read"] == 30


def test_analyse_frames_with_keyword_tables_and_frame_times(root, default_cli_results):
    frames = list(ejecta.open(root / "data_synthetic/default/frames"))  # a sequence of 2-D arrays
    t = shot_tables(root / "data_synthetic/default/shot.toml")
    result = ejecta.analyse_frames(
        frames, times_ms=30.0 + 2.0 * np.arange(30), name="default", target=t["target"],
        camera=t["camera"], curtain=t["curtain"], lines=t["lines"][0], analysis=t["analysis"])
    assert_same_lines(result, default_cli_results)
    # float32 frames hold the 16-bit codes exactly: the same numbers again.
    as_float = ejecta.analyse_frames(np.asarray(frames, dtype=np.float32),
                                     shot=shot_tables(root / "data_synthetic/default/shot.toml"))
    assert_same_lines(as_float, default_cli_results)


def test_a_rendered_shot_in_memory_equals_the_cli_on_its_files(root, rendered_shot):
    _, cli = rendered_shot
    shot = ejecta.render(root / "scenes/synthetic/noisy_blurred.toml")
    assert shot.frames.shape[0] == 15
    assert_same_lines(shot.analyse(), cli)


def test_result_views(root, default_cli_results):
    result = ejecta.analyse(root / "data_synthetic/default/shot.toml", diagnostics=True)
    windows = result.windows
    cli_windows = default_cli_results["lines"][0]["windows"]
    assert len(windows) == len(cli_windows)
    for row, w in zip(windows, cli_windows):
        assert row["line"] == "h80" and row["status"] == w["status"]
        for key in ("t_ms", "theta_rad", "theta_err_rad", "B_mm2"):
            assert (np.isnan(row[key]) and w[key] is None) or row[key] == w[key]
    d = result.diagnostics("h80", 0)
    assert d["profiles"].shape == (len(d["frame_times_ms"]), 128)
    assert d["k"].shape == d["power"].shape and d["ds_mm"] > 0
    assert "h80" in str(result)
    pandas = pytest.importorskip("pandas")
    frame = result.to_pandas()
    assert isinstance(frame, pandas.DataFrame)
    assert list(frame["theta_rad"].fillna(-1)) == [
        -1 if w["theta_rad"] is None else w["theta_rad"] for w in cli_windows]


def test_two_threads_at_once_agree_with_one(root):
    shot = root / "data_synthetic/default/shot.toml"
    stack = ejecta.open(root / "data_synthetic/default/frames")[:]
    tables = shot_tables(shot)
    alone = printed(ejecta.analyse_frames(stack, shot=tables).json["lines"])
    alone_file = printed(ejecta.analyse(shot).json["lines"])
    out = {}

    def run(key, call):
        out[key] = printed(call().json["lines"])

    threads = [threading.Thread(target=run, args=(0, lambda: ejecta.analyse_frames(stack, shot=tables))),
               threading.Thread(target=run, args=(1, lambda: ejecta.analyse(shot)))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert out[0] == alone and out[1] == alone_file


def test_progress_is_called_and_ctrl_c_stops_the_analysis(root):
    import _thread
    shot = root / "data_synthetic/default/shot.toml"
    calls = []
    ejecta.analyse(shot, progress=lambda done, total: calls.append((done, total)))
    assert calls[-1] == (30, 30) and len(calls) == 30

    def interrupt(done, total):
        if done == 3:
            _thread.interrupt_main()  # as Ctrl-C: a SIGINT pending for the main thread

    seen = []
    with pytest.raises(KeyboardInterrupt):
        ejecta.analyse(shot, progress=lambda d, t: (seen.append(d), interrupt(d, t)))
    assert seen[-1] < 30  # stopped inside the call, not after it
