"""ejecta: crater-ray patterns in high-speed video of ejecta curtains, from Python.

A thin layer over the C++ library that the ``ejecta`` command runs: the same reader of shot.toml
keys, the same analysis, the same numbers as its results.json.

    >>> import ejecta
    >>> result = ejecta.analyse("data_synthetic/default/shot.toml")
    >>> result.windows["theta_rad"]            # numpy structured array, one row per window
    >>> result.to_pandas()                     # when pandas is installed

Frames already in memory (numpy arrays, a PIMS reader) go to ``analyse_frames`` with the
shot.toml's tables as keyword dicts; ``open`` reads every frame format the tool reads. Bad input
raises ``InputError`` (a ``ValueError``) with the command line's one-line message. Long calls
release the GIL and stop on Ctrl-C. docs/python.md is the reference.
"""

import builtins as _builtins
import operator as _operator
import os as _os

import numpy as _np

from . import _ejecta

__all__ = [
    "InputError",
    "Result",
    "Frames",
    "RenderedShot",
    "analyse",
    "analyse_frames",
    "open",
    "particles",
    "render",
    "simulate",
]

__version__ = _ejecta.__version__

InputError = _ejecta.InputError
InputError.__module__ = "ejecta"
InputError.__doc__ = (
    "Bad input: the message names the file (or keyword), the key or frame, and what is wrong.")

# results.json's window fields, in its order, with the structured array's types.
_WINDOW_FIELDS = [
    ("t_ms", "f8"), ("t_over_tau", "f8"), ("frames", "i8"), ("frames_used", "i8"),
    ("r_mm", "f8"), ("radius_mm", "f8"), ("lambda_mm", "f8"), ("lambda_err_mm", "f8"),
    ("theta_rad", "f8"), ("theta_err_rad", "f8"), ("A", "f8"), ("B_mm2", "f8"),
    ("B_err_mm2", "f8"),
]


class Result:
    """An analysis' results: the fields of results.json, and its windows as arrays.

    Attributes:
        json: the dict of results.json's fields ("shot", "tau_ms", "lines", "settings", ...),
            numbers exactly as the command line writes them, None where it writes null.
        shot: the shot's name.
        tau_ms: tau = sqrt(D_c / g) in ms.
        lines: results.json's lines (dicts), each with its "windows".
        settings: what produced the numbers (results.json "settings").
        table: the table ``ejecta analyse`` prints.
    """

    def __init__(self, json, diagnostics, table):
        self.json = json
        self.shot = json["shot"]
        self.tau_ms = json["tau_ms"]
        self.lines = json["lines"]
        self.settings = json["settings"]
        self.table = table
        self._diagnostics = diagnostics

    def records(self):
        """One dict per (line, window): results.json's window fields with "line" first."""
        out = []
        for line in self.lines:
            for w in line["windows"]:
                row = {"line": line["name"]}
                row.update(w)
                out.append(row)
        return out

    @property
    def windows(self):
        """Every window of every line as a numpy structured array.

        Fields: line, the numeric fields of results.json (float, NaN where it writes null;
        frames and frames_used integers), status and message ("" when ok).
        """
        rows = self.records()
        width = max([len(r["line"]) for r in rows] + [1])
        mwidth = max([len(r.get("message", "")) for r in rows] + [1])
        dtype = [("line", f"U{width}")] + _WINDOW_FIELDS + [
            ("status", "U16"), ("message", f"U{mwidth}")]
        out = _np.empty(len(rows), dtype=dtype)
        for i, r in enumerate(rows):
            values = [r["line"]]
            for name, kind in _WINDOW_FIELDS:
                v = r.get(name)
                values.append(_np.nan if v is None else v)
            values += [r["status"], r.get("message", "")]
            out[i] = tuple(values)
        return out

    def to_pandas(self):
        """The windows as a pandas DataFrame (one row per line and window; None as NaN)."""
        try:
            import pandas
        except ImportError as e:
            raise ImportError("to_pandas() needs pandas (Debian: python3-pandas)") from e
        return pandas.DataFrame.from_records(self.records())

    def diagnostics(self, line=0, window=None):
        """The profiles and spectrum of the windows of one line (by index or name).

        Needs ``diagnostics=True`` at analysis (or a shot.toml asking for them). Returns, for
        one window (or a list over all windows when ``window`` is None), a dict of numpy
        arrays: profiles (frames x samples, the resampled profiles), frame_times_ms, ds_mm,
        k and power (the noise-subtracted mean spectrum), noise_level, noise_sigma, period,
        silhouette_left_px, silhouette_right_px; None for a window that kept none.
        """
        if isinstance(line, str):
            names = [l["name"] for l in self.lines]
            if line not in names:
                raise KeyError(f"no line {line!r} (lines: {', '.join(names)})")
            line = names.index(line)
        per_window = self._diagnostics[line]
        if all(d is None for d in per_window):
            raise ValueError("no diagnostics kept: analyse with diagnostics=True")
        return per_window if window is None else per_window[window]

    def __repr__(self):
        return self.table

    __str__ = __repr__


def _progress_arg(progress):
    if progress is not None and not callable(progress):
        raise TypeError("progress must be callable (done, total) or None")
    return progress


def analyse(shot_toml, *, diagnostics=False, progress=None, threads=0):
    """Analyses a shot as ``ejecta analyse SHOT.toml`` does; returns a Result.

    Args:
        shot_toml: path of the shot.toml.
        diagnostics: keep each window's profiles and spectra (Result.diagnostics).
        progress: optional callable(frames_done, frames_total), called after each frame.
        threads: threads decoding a folder of frames (0: one per core); the results do not
            depend on it.

    Warnings the command line prints (bands clipped to a short line) are Python warnings.
    Raises InputError for bad input, with the command line's message.
    """
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 0:
        raise ValueError(f"threads must be an integer >= 0 (0: one per core), got {threads!r}")
    json, diag, table = _ejecta.analyse(_os.fspath(shot_toml), bool(diagnostics),
                                        _progress_arg(progress), threads)
    return Result(json, diag, table)


def analyse_frames(frames, times_ms=None, *, shot=None, name=None, interval_ms=None,
                   first_ms=None, first_index=None, last_index=None, stride=None, target=None,
                   camera=None, curtain=None, lines=None, analysis=None, metadata=None,
                   diagnostics=False, progress=None):
    """Analyses frames held in memory; returns a Result.

    Args:
        frames: a numpy array (T, H, W) or (T, H, W, C) of uint8, uint16 or float32 (read in
            place, not copied; other number types are cast to float32 once), or any sequence
            of 2-D arrays (a list, a PIMS reader: read one frame at a time, each copied once).
            Colour frames are BGR(A), as the library reads them.
        times_ms: each frame's time after impact (ms), increasing; else interval_ms and
            first_ms (the [frames] keys) give frame i the time first_ms + i interval_ms.
        shot: a dict of shot.toml's tables (e.g. tomllib.load of a shot.toml, without
            [frames].source); the keyword arguments below replace its tables.
        name, interval_ms, first_ms, first_index, last_index, stride: the shot.toml keys of the
            same names (top level and [frames]); name defaults to "frames".
        target, camera, curtain, analysis, metadata: dicts of the [target], [camera],
            [curtain], [analysis] and [metadata] tables, with their keys.
        lines: a list of dicts, the [[lines]] (one dict for a single line).
        diagnostics, progress: as for analyse().

    Every key is checked by the same reader as a shot.toml's: an unknown key raises InputError
    "analyse_frames: [camera].mm_per_pz: unknown key (did you mean mm_per_px?)".
    """
    tables = {}
    if shot is not None:
        for key, value in dict(shot).items():
            tables[key] = dict(value) if isinstance(value, dict) else value
    if name is not None:
        tables["name"] = name
    tables.setdefault("name", "frames")
    frame_keys = {"interval_ms": interval_ms, "first_ms": first_ms, "first_index": first_index,
                  "last_index": last_index, "stride": stride}
    given = {k: v for k, v in frame_keys.items() if v is not None}
    if given:
        tables["frames"] = {**tables.get("frames", {}), **given}
    for key, value in (("target", target), ("camera", camera), ("curtain", curtain),
                       ("analysis", analysis), ("metadata", metadata)):
        if value is not None:
            tables[key] = value
    if lines is not None:
        tables["lines"] = [lines] if isinstance(lines, dict) else list(lines)
    if times_ms is not None:
        times_ms = [float(t) for t in _np.asarray(times_ms, dtype=float).ravel()]
    json, diag, table = _ejecta.analyse_frames(frames, times_ms, tables, bool(diagnostics),
                                               _progress_arg(progress))
    return Result(json, diag, table)


class Frames:
    """A frame source opened by ejecta.open(): a directory of images, a multi-page TIFF, a
    video, a Phantom .cine file, a Photron .mraw (every format the command line reads).

    len(frames), frames[i] (a numpy array (H, W) or (H, W, C), as stored: uint8, uint16 or
    float32; colour is BGR), frames[a:b:c] and frames[[i, j]] (a stacked array), iteration.

    Attributes:
        metadata: a dict, as `ejecta info` prints it: source, format, frames, width, height,
            channels, bits_stored, bits_used, frame_rate_hz, first_image_no, trigger_ms (None
            where the file does not say) and, for a .cine or .mraw, its camera header ("cine",
            "mraw").
        times_ms: each frame's time (ms after impact) when the source records them (times.csv,
            .cine), else None.
    """

    def __init__(self, source):
        self.source = _os.fspath(source)
        self._reader = _ejecta.Reader(self.source)
        self.metadata = self._reader.metadata()
        times = [self._reader.time_ms(i) for i in range(len(self._reader))]
        self.times_ms = None if any(t is None for t in times) else times

    def __len__(self):
        return len(self._reader)

    def _index(self, i):
        n = len(self)
        i = _operator.index(i)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(f"frame index out of range ({n} frames)")
        return i

    def __getitem__(self, key):
        if isinstance(key, slice):
            return self._stack(range(*key.indices(len(self))))
        if isinstance(key, (list, tuple, _np.ndarray)):
            return self._stack(self._index(i) for i in key)
        return self._reader.read(self._index(key))

    def _stack(self, indices):
        frames = [self._reader.read(i) for i in indices]
        if not frames:
            shape = (0, self.metadata["height"], self.metadata["width"])
            return _np.empty(shape, dtype=self[0].dtype)
        return _np.stack(frames)

    def __iter__(self):
        for i in range(len(self)):
            yield self._reader.read(i)

    def frame_name(self, i):
        """How messages name frame i (its file, or "FILE frame i")."""
        return self._reader.frame_name(self._index(i))

    def __repr__(self):
        m = self.metadata
        return (f"ejecta.Frames({self.source!r}: {m['frames']} frames {m['width']}x"
                f"{m['height']}, {m['bits_used']} of {m['bits_stored']} bits, {m['format']})")


def open(source):  # noqa: A001 (the frame reader's natural name, as in PIMS)
    """Opens a frame source (directory, TIFF stack, video, .cine) as a Frames."""
    return Frames(source)


def particles(*sources, **options):
    """The particle-based theta_c of snapshots (``ejecta particles``; docs/method.md section 12).

    Args:
        sources: LIGGGHTS ``dump custom`` files (plain or .gz, several timesteps allowed), or
            dicts of numpy arrays: positions (N, 3) m, velocities (N, 3) m/s, and optionally
            type, radius, id (N), box_lo, box_hi (3 numbers, m; default the positions' bounds),
            step, time_s. A list of them may be given as one argument.
        options: the command's options by their names: axis_mm=(x, y), bed_height_mm,
            band_mm=(lo, hi), bins, fit_band=(lo, hi), bed_type, projectile_radius_mm, dt_s,
            crater_mm, crater_from_bed, subtract_poisson, box_correction.

    Returns the dict of curtain.json's fields (without "tool" and "made_from").
    """
    known = {"axis_mm", "bed_height_mm", "band_mm", "bins", "fit_band", "bed_type",
             "projectile_radius_mm", "dt_s", "crater_mm", "crater_from_bed",
             "subtract_poisson", "box_correction"}
    unknown = sorted(set(options) - known)
    if unknown:
        raise InputError(f"particles: {unknown[0]}: unknown option (options: "
                         f"{', '.join(sorted(known))})")
    flat = []
    for s in sources:
        flat.extend(s if isinstance(s, (list, tuple)) else [s])
    if not flat:
        raise InputError("particles: no snapshots given")
    return _ejecta.particles(flat, options)


class RenderedShot:
    """An analytic scene rendered in memory (ejecta.render(scene) without out).

    Attributes:
        frames: numpy array (T, H, W), the frames ``ejecta render`` writes.
        shot_toml: the text of the shot.toml it writes (its [frames].source is "frames").
        truth: the dict of truth.json: the known theta_c.
    """

    def __init__(self, frames, shot_toml, truth):
        self.frames = frames
        self.shot_toml = shot_toml
        self.truth = truth

    def shot(self):
        """The shot.toml's tables as a dict, without [frames].source (for analyse_frames)."""
        import tomllib
        tables = tomllib.loads(self.shot_toml)
        tables.get("frames", {}).pop("source", None)
        return tables

    def analyse(self, **kwargs):
        """analyse_frames(self.frames, shot=self.shot(), **kwargs)."""
        return analyse_frames(self.frames, shot=self.shot(), **kwargs)


def render(scene, out=None, *, progress=None):
    """Renders a synthetic shot with a known answer (``ejecta render``).

    With ``out``: writes OUT/frames/, OUT/shot.toml and OUT/truth.json for an analytic curtain
    or a particle scene, and returns {"frames", "shot_toml", "truth_json", "truth"}. Without:
    an analytic curtain's frames in memory, as a RenderedShot. progress(done, total) after
    each frame.
    """
    import json
    if out is None:
        frames, text, truth = _ejecta.render_frames(_os.fspath(scene), _progress_arg(progress))
        return RenderedShot(frames, text, truth)
    summary = _ejecta.render(_os.fspath(scene), _os.fspath(out), _progress_arg(progress))
    with _builtins.open(summary["truth_json"]) as f:
        summary["truth"] = json.load(f)
    return summary


def simulate(scene, out, *, progress=None, threads=0, checkpoint=True, crater_from_bed=False):
    """Runs a DEM scene (``ejecta simulate SCENE --out OUT``): writes OUT's ``dump custom``
    snapshots, analyses each (the particle analysis of ``ejecta particles``) and writes
    OUT/curtain.json and OUT/curtain.csv, the command line's files.

    Args:
        scene: the scene TOML.
        out: the folder for the snapshots, curtain.json and curtain.csv (and the checkpoint
            while it runs).
        progress: optional callable(dict) with phase, t_s, end_s, until_at_rest, steps,
            particle_steps_per_s (and asleep_fraction where the scene sleeps), called about
            twice a second.
        threads: OpenMP threads (0: the scene's).
        checkpoint: keep OUT/checkpoint.state while running, so that the same call resumes.
        crater_from_bed: t/tau from D_c measured on the last snapshot's bed surface
            (``--crater-from-bed``) instead of the paper's 155 mm.

    Returns {"status", "message", "resumed", "phases", "snapshots", "curtain_json", "curtain"};
    each snapshot a dict with file, t_s, step, axis_mm, bed_height_mm, band_particles;
    curtain_json the path of OUT/curtain.json and curtain its content as a dict.
    """
    if progress is not None and not callable(progress):
        raise TypeError("progress must be callable (dict) or None")
    return _ejecta.simulate(_os.fspath(scene), _os.fspath(out), progress, int(threads),
                            bool(checkpoint), bool(crater_from_bed))

