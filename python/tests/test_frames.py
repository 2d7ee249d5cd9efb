"""ejecta.open reads what the command line reads; analyse_frames reads the caller's frames without
copying a numpy stack and fetches each frame of a sequence once."""

import gc
import json
import subprocess

import numpy as np
import pytest

import ejecta


def test_open_reads_a_directory(root):
    frames = ejecta.open(root / "data_synthetic/default/frames")
    assert len(frames) == 30
    m = frames.metadata
    assert (m["format"], m["frames"], m["width"], m["height"]) == ("directory", 30, 352, 130)
    assert m["bits_stored"] == 16
    first = frames[0]
    assert first.shape == (130, 352) and first.dtype == np.uint16
    assert np.array_equal(frames[-1], frames[29])
    assert frames[2:8:3].shape == (2, 130, 352)
    assert np.array_equal(frames[2:8:3][1], frames[5])
    assert np.array_equal(frames[[0, 29]][1], frames[29])
    assert frames[5:5].shape == (0, 130, 352)
    assert frames.times_ms is None
    assert frames.frame_name(0).endswith("f0000.png")
    with pytest.raises(IndexError):
        frames[30]


class CountingSequence:
    """A sequence of frames (as a PIMS reader is) that counts how often each is fetched."""

    def __init__(self, frames):
        self.frames = frames
        self.fetched = [0] * len(frames)

    def __len__(self):
        return len(self.frames)

    def __getitem__(self, i):
        self.fetched[i] += 1
        return self.frames[i]


def default_tables(root):
    import tomllib
    with open(root / "data_synthetic/default/shot.toml", "rb") as f:
        t = tomllib.load(f)
    del t["frames"]["source"]
    return t


def test_a_sequence_is_read_one_frame_at_a_time_once(root):
    frames = list(ejecta.open(root / "data_synthetic/default/frames"))
    seq = CountingSequence(frames)
    ejecta.analyse_frames(seq, shot=default_tables(root))
    # Frame 0 twice (its size when opening, then its analysis), every other frame once.
    assert seq.fetched == [2] + [1] * 29


def peak_rss_growth(call):
    """Bytes the process' peak resident size grew by during call() (Linux: VmHWM, reset first)."""
    gc.collect()
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")  # resets the peak to the current resident size

    def vm(key):
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
        raise AssertionError(key)

    before = vm("VmRSS")
    call()
    return vm("VmHWM") - before


def test_a_numpy_stack_is_read_in_place(root):
    # The shipped frames on a canvas 12 times as tall: a copy of the stack (30 frames, 33 MB)
    # would dwarf what one frame's analysis holds (its float image, a few frames' size).
    small = ejecta.open(root / "data_synthetic/default/frames")[:]
    # np.full writes every page (np.zeros' untouched pages would become resident when first
    # read, which would look like a copy).
    stack = np.full((30, 130 * 12, 352), 0, np.uint16)
    stack[:, :130, :] = small
    frame_bytes = stack[0].nbytes
    tables = default_tables(root)
    ejecta.analyse_frames(stack[:2], shot=tables)  # warm up: FFTW plans, first allocations
    growth = peak_rss_growth(lambda: ejecta.analyse_frames(stack, shot=tables))
    assert growth < 10 * frame_bytes, (growth, stack.nbytes)
    # The same frames given as a list of arrays: each is copied when read, one at a time.
    frames = list(stack)
    growth = peak_rss_growth(lambda: ejecta.analyse_frames(frames, shot=tables))
    assert growth < 10 * frame_bytes, (growth, stack.nbytes)


def test_open_reads_a_photron_recording_with_its_header(root, cli):
    frames = ejecta.open(root / "data/mraw/beam.cihx")
    m = frames.metadata
    assert (m["format"], m["frames"], m["width"], m["height"]) == ("mraw", 4, 1024, 80)
    assert m["mraw"]["skip_frame"] == 2500 and m["bits_used"] == 12
    # frame 0 as data/mraw/expected_frames.csv lists it
    f0 = frames[0]
    assert f0.dtype == np.uint16 and int(f0.sum()) == 62998095 and int(f0[0, 0]) == 76
    assert frames.times_ms == [0.0, 50.0, 100.0, 150.0]
    # the same metadata `ejecta info` prints
    info = json.loads(subprocess.run([cli, "info", str(root / "data/mraw/beam.cihx")],
                                     check=True, capture_output=True, text=True).stdout)
    assert {k: v for k, v in m.items() if k != "source"} == \
        {k: v for k, v in info.items() if k != "source"}
