"""Importers: measured data (CSV, WAV, MATLAB) into the pistonslap recording format.

What a file's columns mean comes from an :class:`ImportSpec`, given as a
small YAML sidecar (``data.csv`` -> ``data.yaml`` beside it, or any path)
and/or on the command line (which wins). Example sidecar::

    speed_rpm: 2000
    load_Nm: 80
    engine: toyota_3sfe
    fs: 25600            # Hz; or time_column: t   (CSV); WAV files carry fs
    channels:
      accel:  {column: ch0, unit: m/s^2, quantity: acceleration, scale: 9.80665,
               location: "block, cyl 1 major thrust"}
      tacho:  {column: ch1, unit: V, quantity: tacho}
      pressure_1: {column: p1, unit: Pa, quantity: pressure, scale: 1.0e5, cylinder: 1}

``column`` is a header name or a 0-based index (WAV: the channel index;
MATLAB: a variable name, ``struct.field`` inside a struct, and ``NAME:K``
for column K, 0-based, of a matrix with one channel per column or row).
``scale`` multiplies the raw values into ``unit`` (SI); for integer WAV
data the raw value is first normalised to [-1, 1). Every importer checks
what it reads (NaN/Inf, missing columns, too few samples, unequal sample
spacing) and writes nothing unless the whole file is valid. Channels in
``require`` (default ``accel`` and ``tacho``) must be mapped.

TDMS and MDF4 are not supported here: their maintained readers (npTDMS,
asammdf) are not dependencies of pistonslap; export to CSV or WAV, or read
them with those libraries and build a :class:`~pistonslap.recording.Recording`.
"""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_path
from ..config import (ConfigError, PistonslapError, check_choice, check_positive, check_range,
                      from_mapping, load_yaml)
from ..recording import QUANTITIES, Channel, Recording


class ImportError_(PistonslapError):
    """An input file cannot be imported; the message names the file, the place and the problem."""


@dataclass(frozen=True)
class ChannelSpec:
    """Where one recording channel comes from in the input file."""
    column: str | int                 #: header name or 0-based column/channel index
    unit: str                         #: SI unit after scaling
    quantity: str                     #: one of pistonslap.recording.QUANTITIES
    scale: float = 1.0                #: raw value x scale = value in ``unit``
    offset: float = 0.0               #: added after scaling, in ``unit``
    cylinder: int | None = None
    location: str | None = None

    def __post_init__(self):
        check_choice("quantity", self.quantity, QUANTITIES)
        if not self.unit:
            raise ConfigError("unit", self.unit, "a non-empty SI unit string")
        check_range("scale", self.scale)
        if self.scale == 0:
            raise ConfigError("scale", self.scale, "a non-zero number")
        check_range("offset", self.offset)
        if isinstance(self.column, int) and self.column < 0:
            raise ConfigError("column", self.column, "a header name or an index >= 0")
        if self.cylinder is not None:
            check_range("cylinder", self.cylinder, 1, 16)


@dataclass(frozen=True)
class ImportSpec:
    """Metadata and channel mapping of one input file."""
    speed_rpm: float
    load_Nm: float
    channels: dict[str, ChannelSpec]
    engine: str = "toyota_3sfe"
    fs: float | None = None           #: Hz (CSV without time column); WAV: must match if given
    time_column: str | int | None = None  #: CSV column of times in s (fs derived from it)
    description: str = ""
    require: tuple[str, ...] = ("accel", "tacho")
    delimiter: str | None = None      #: CSV delimiter (None = sniff , ; tab)

    def __post_init__(self):
        check_range("speed_rpm", self.speed_rpm, 0, 20000, lo_open=True)
        check_range("load_Nm", self.load_Nm, -5000, 5000)
        if self.fs is not None:
            check_positive("fs", self.fs)
        if not self.channels:
            raise ConfigError("channels", {}, "a mapping of channel name -> {column, unit, quantity}")
        missing = [r for r in self.require if r not in self.channels]
        if missing:
            raise ConfigError("channels", sorted(self.channels),
                              "a mapping that includes the required channel(s) " + ", ".join(missing))


def _channel_arg(text: str) -> tuple[str, dict]:
    """``accel=ch0,unit=m/s^2,quantity=acceleration,scale=9.81`` -> (name, mapping)."""
    name, sep, rest = text.partition("=")
    if not sep or not name or not rest:
        raise ConfigError("--channel", text, "NAME=COLUMN[,unit=U][,quantity=Q][,scale=S][,cylinder=N]")
    parts = rest.split(",")
    m: dict[str, Any] = {"column": _maybe_int(parts[0])}
    for p in parts[1:]:
        k, s, v = p.partition("=")
        if not s:
            raise ConfigError("--channel", text, "KEY=VALUE items after the column, e.g. unit=V")
        if k in ("scale", "offset"):
            try:
                v = float(v)
            except ValueError:
                raise ConfigError(f"--channel {name}.{k}", v, "a number") from None
        elif k == "cylinder":
            v = _maybe_int(v)
        m[k] = v
    defaults = {"accel": ("m/s^2", "acceleration"), "tacho": ("V", "tacho")}
    if name in defaults:
        m.setdefault("unit", defaults[name][0])
        m.setdefault("quantity", defaults[name][1])
    if name.startswith("pressure_"):
        m.setdefault("unit", "Pa")
        m.setdefault("quantity", "pressure")
        if name[9:].isdigit():
            m.setdefault("cylinder", int(name[9:]))
    return name, m


def _maybe_int(v):
    return int(v) if isinstance(v, str) and v.isdigit() else v


def build_spec(data_path: str | Path, sidecar: str | Path | None = None,
               overrides: dict[str, Any] | None = None, channel_args: list[str] | None = None) -> ImportSpec:
    """An :class:`ImportSpec` from a sidecar YAML (explicit, or ``<data>.yaml`` beside the
    data if present) updated with command-line ``overrides`` and ``--channel`` items."""
    data_path = Path(data_path)
    mapping: dict[str, Any] = {}
    if sidecar is None:
        for suf in (".yaml", ".yml"):
            cand = data_path.with_suffix(suf)
            if cand.is_file():
                sidecar = cand
                break
    if sidecar is not None:
        mapping = load_yaml(sidecar)
    mapping = dict(mapping)
    for k, v in (overrides or {}).items():
        if v is not None:
            mapping[k] = v
    if channel_args:
        chans = dict(mapping.get("channels") or {})
        for text in channel_args:
            name, m = _channel_arg(text)
            chans[name] = m
        mapping["channels"] = chans
    where = f"import spec ({sidecar})" if sidecar else "import spec"
    return from_mapping(ImportSpec, mapping, where)


# -------------------------------------------------------------------- CSV ---

def read_csv_table(path: str | Path, delimiter: str | None = None) -> tuple[list[str] | None, np.ndarray]:
    """Header (or None) and a 2-D float array of a numeric CSV; errors name row and column."""
    path = Path(path)
    if not path.is_file():
        raise ImportError_(f"{path}: no such file")
    text = path.read_text(encoding="utf-8-sig", errors="replace")
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise ImportError_(f"{path}: empty file; allowed: a header line and numeric rows")
    if delimiter is None:
        try:
            delimiter = csv.Sniffer().sniff(lines[0] + "\n" + (lines[1] if len(lines) > 1 else ""),
                                            delimiters=",;\t ").delimiter
        except csv.Error:
            delimiter = ","
    rows = list(csv.reader(io.StringIO("\n".join(lines)), delimiter=delimiter, skipinitialspace=True))
    header = None
    try:
        [float(v) for v in rows[0]]
    except ValueError:
        header = [h.strip() for h in rows[0]]
        rows = rows[1:]
    if len(rows) < 2:
        raise ImportError_(f"{path}: {len(rows)} data rows; allowed: >= 2")
    ncol = len(header) if header else len(rows[0])
    data = np.empty((len(rows), ncol))
    first_line = 2 if header else 1
    for i, r in enumerate(rows):
        if len(r) != ncol:
            raise ImportError_(f"{path}: line {i + first_line} has {len(r)} fields; allowed: {ncol} "
                               "(as in the first line)")
        for j, v in enumerate(r):
            try:
                data[i, j] = float(v)
            except ValueError:
                name = header[j] if header else j
                raise ImportError_(f"{path}: line {i + first_line}, column {name!r}: {v!r} is not "
                                   "a number") from None
    return header, data


def _column_index(col, header, ncol, path, what) -> int:
    if isinstance(col, int):
        if col >= ncol:
            raise ImportError_(f"{path}: {what} column index {col}; allowed: 0..{ncol - 1}")
        return col
    if header is None:
        raise ImportError_(f"{path}: {what} column {col!r} named but the file has no header; "
                           f"allowed: an index 0..{ncol - 1}")
    if col not in header:
        raise ImportError_(f"{path}: {what} column {col!r} is missing; columns present: "
                           + ", ".join(header))
    return header.index(col)


def _check_finite(x: np.ndarray, path, name: str, first_line: int = 0) -> None:
    bad = ~np.isfinite(x)
    if bad.any():
        i = int(np.argmax(bad))
        where = f"line {i + first_line}" if first_line else f"sample {i}"
        raise ImportError_(f"{path}: channel '{name}' has {int(bad.sum())} NaN/Inf values (first at "
                           f"{where}); allowed: finite numbers only")


def import_csv(path: str | Path, spec: ImportSpec) -> Recording:
    """Read a numeric CSV (one column per channel) into a Recording (``source="measurement"``)."""
    header, table = read_csv_table(path, spec.delimiter)
    first_line = 2 if header else 1
    ncol = table.shape[1]
    if spec.time_column is not None:
        ti = _column_index(spec.time_column, header, ncol, path, "time")
        t = table[:, ti]
        _check_finite(t, path, "time", first_line)
        dt = np.diff(t)
        if np.any(dt <= 0):
            i = int(np.argmax(dt <= 0))
            raise ImportError_(f"{path}: time column decreases or repeats at line {i + 1 + first_line}; "
                               "allowed: strictly increasing times in s")
        fs = 1.0 / float(np.median(dt))
        if np.max(np.abs(dt * fs - 1.0)) > 0.01:
            raise ImportError_(f"{path}: sample spacing varies by more than 1% "
                               f"({dt.min():.4g}..{dt.max():.4g} s); allowed: uniform sampling")
        if spec.fs is not None and abs(fs - spec.fs) > 1e-3 * spec.fs:
            raise ImportError_(f"{path}: fs from the time column is {fs:.6g} Hz but fs = {spec.fs:g} "
                               "was given; allowed: one of them, or both agreeing")
    elif spec.fs is not None:
        fs = float(spec.fs)
    else:
        raise ConfigError("fs", None, "a sample rate in Hz (--fs or fs: in the sidecar) or a time_column")
    chans = {}
    for name, cs in spec.channels.items():
        j = _column_index(cs.column, header, ncol, path, f"channel '{name}'")
        x = table[:, j]
        _check_finite(x, path, name, first_line)
        chans[name] = Channel(x * cs.scale + cs.offset, fs, cs.unit, cs.quantity, cs.cylinder, cs.location)
    return _recording(path, spec, chans)


def _recording(path, spec: ImportSpec, chans) -> Recording:
    from ..recording import RecordingError
    try:
        return Recording(spec.speed_rpm, spec.load_Nm, spec.engine, "measurement", chans,
                         description=spec.description or f"imported from {Path(path).name}")
    except RecordingError as e:
        raise ImportError_(f"{path}: {e}") from None


# -------------------------------------------------------------------- WAV ---

def import_wav(path: str | Path, spec: ImportSpec) -> Recording:
    """Read a (multi-channel) WAV file; ``column`` is the channel index, fs comes from the file."""
    from scipy.io import wavfile
    path = Path(path)
    if not path.is_file():
        raise ImportError_(f"{path}: no such file")
    try:
        fs, raw = wavfile.read(path)
    except (ValueError, OSError) as e:
        raise ImportError_(f"{path}: not a readable WAV file ({e})") from None
    if spec.fs is not None and abs(fs - spec.fs) > 1e-6 * spec.fs:
        raise ImportError_(f"{path}: the file's sample rate is {fs} Hz but fs = {spec.fs:g} was given; "
                           "allowed: the file's rate (or leave fs out)")
    raw = raw.reshape(raw.shape[0], -1)
    if np.issubdtype(raw.dtype, np.integer):
        info = np.iinfo(raw.dtype)
        if info.min == 0:  # unsigned 8-bit PCM is offset binary
            x = (raw.astype(float) - (info.max + 1) / 2) / ((info.max + 1) / 2)
        else:
            x = raw.astype(float) / -float(info.min)
    else:
        x = raw.astype(float)
    nch = x.shape[1]
    chans = {}
    for name, cs in spec.channels.items():
        if not isinstance(cs.column, int):
            raise ImportError_(f"{path}: channel '{name}' column {cs.column!r}; allowed: a channel index "
                               f"0..{nch - 1} (WAV files have no column names)")
        if cs.column >= nch:
            raise ImportError_(f"{path}: channel '{name}' is WAV channel {cs.column} but the file has "
                               f"{nch}; allowed: 0..{nch - 1}")
        y = x[:, cs.column]
        _check_finite(y, path, name)
        chans[name] = Channel(y * cs.scale + cs.offset, float(fs), cs.unit, cs.quantity, cs.cylinder,
                              cs.location)
    return _recording(path, spec, chans)


def write_wav(path: str | Path, rec: Recording, names: list[str], full_scale: dict[str, float]) -> Path:
    """Write channels as a float32 WAV (each divided by its ``full_scale``), atomically.

    For round-trip tests and for handing recordings to audio tools.
    """
    from scipy.io import wavfile
    fs = {rec[n].fs for n in names}
    if len(fs) != 1:
        raise ConfigError("names", names, "channels with one common fs")
    n = min(rec[nm].data.size for nm in names)
    data = np.stack([rec[nm].data[:n] / full_scale[nm] for nm in names], axis=1).astype(np.float32)
    path = Path(path)
    with atomic_path(path) as tmp:
        wavfile.write(tmp, int(round(fs.pop())), data)
    return path


# ----------------------------------------------------------------- MATLAB ---

def _mat_path(column) -> tuple[str, int | None]:
    """``"data.accel:2"`` -> (``"data.accel"``, 2); ``"X105_DE_time"`` -> (name, None)."""
    text = str(column)
    name, sep, k = text.rpartition(":")
    if sep and k.strip().isdigit() and name:
        return name.strip(), int(k)
    return text.strip(), None


def _mat_v5_variables(path: Path) -> dict:
    from scipy.io import loadmat
    return loadmat(path, squeeze_me=True, struct_as_record=False)


def _mat_v5_get(tree: dict, name: str, path, what: str):
    obj: Any = tree
    for i, part in enumerate(name.split(".")):
        if isinstance(obj, dict):
            ok = part in obj and not part.startswith("__")
            val = obj.get(part)
            have = [k for k in obj if not k.startswith("__")]
        else:                                   # a MATLAB struct (scipy mat_struct)
            have = list(getattr(obj, "_fieldnames", []) or [])
            ok = part in have
            val = getattr(obj, part, None)
        if not ok:
            where = ".".join(name.split(".")[:i]) or "the file"
            raise ImportError_(f"{path}: {what} variable {name!r} is missing ({part!r} not in {where}); "
                               "present: " + (", ".join(sorted(have)) or "none"))
        obj = val
    return obj


def _mat_v73_get(f, name: str, path, what: str):
    import h5py
    key = "/".join(name.split("."))
    if key not in f or not isinstance(f[key], h5py.Dataset):
        have = sorted(k for k in f.keys() if not k.startswith("#"))
        raise ImportError_(f"{path}: {what} variable {name!r} is missing; present: "
                           + (", ".join(have) or "none"))
    # HDF5 holds MATLAB's column-major arrays transposed: (n, k) in MATLAB reads (k, n)
    return np.asarray(f[key][...]).T


def _mat_column(arr, name: str, k: int | None, path, what: str) -> np.ndarray:
    a = np.asarray(arr)
    if a.dtype.kind not in "iufb":
        raise ImportError_(f"{path}: {what} variable {name!r} holds {a.dtype} data; allowed: a numeric "
                           "vector or matrix")
    a = np.squeeze(a)
    if a.ndim == 1:
        if k not in (None, 0):
            raise ImportError_(f"{path}: {what} {name}:{k}: {name!r} is a vector; allowed: {name} or {name}:0")
        return a.astype(float)
    if a.ndim != 2:
        raise ImportError_(f"{path}: {what} variable {name!r} has shape {a.shape}; allowed: a vector or a "
                           "matrix with one channel per column")
    if a.shape[0] < a.shape[1]:                 # the samples run along the longer axis
        a = a.T
    if k is None or k >= a.shape[1]:
        raise ImportError_(f"{path}: {what} variable {name!r} is a {a.shape[0]} x {a.shape[1]} matrix; "
                           f"allowed: {name}:K with K in 0..{a.shape[1] - 1} (the channel's column)")
    return a[:, k].astype(float)


def import_mat(path: str | Path, spec: ImportSpec) -> Recording:
    """Read a MATLAB .mat file (v4-v7 through scipy, v7.3 through h5py) into a Recording.

    ``column`` names the variable (see the module docstring); ``fs`` must be given, as
    .mat files hold no standard sample-rate field.
    """
    path = Path(path)
    if not path.is_file():
        raise ImportError_(f"{path}: no such file")
    if spec.fs is None:
        raise ConfigError("fs", None, "a sample rate in Hz (--fs or fs: in the sidecar); .mat files "
                          "carry none")
    import h5py
    get = None
    if not h5py.is_hdf5(path):                  # v4-v7; v7.3 is HDF5 behind a 512-byte header
        try:
            tree = _mat_v5_variables(path)
        except (ValueError, TypeError, OSError, NotImplementedError) as e:
            raise ImportError_(f"{path}: not a readable MATLAB file ({e})") from None
        get = lambda name, what: _mat_v5_get(tree, name, path, what)   # noqa: E731
    chans = {}
    h5 = None
    try:
        if get is None:
            try:
                h5 = h5py.File(path, "r")
            except OSError as e:
                raise ImportError_(f"{path}: not a readable MATLAB v7.3 file ({e})") from None
            get = lambda name, what: _mat_v73_get(h5, name, path, what)   # noqa: E731
        for name, cs in spec.channels.items():
            var, k = _mat_path(cs.column)
            what = f"channel '{name}'"
            y = _mat_column(get(var, what), var, k, path, what)
            _check_finite(y, path, name)
            chans[name] = Channel(y * cs.scale + cs.offset, float(spec.fs), cs.unit, cs.quantity,
                                  cs.cylinder, cs.location)
    finally:
        if h5 is not None:
            h5.close()
    return _recording(path, spec, chans)


IMPORTERS = {"csv": import_csv, "wav": import_wav, "mat": import_mat}


def import_file(kind: str, path: str | Path, spec: ImportSpec, out: str | Path) -> Path:
    """Import ``path`` with the ``kind`` importer and write the recording atomically to ``out``.

    Nothing is written when any check fails.
    """
    check_choice("format", kind, tuple(IMPORTERS))
    rec = IMPORTERS[kind](path, spec)
    return rec.write(out)
