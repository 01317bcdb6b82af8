"""One recording format for simulated and measured data (HDF5, one file per operating point).

Layout (``format = "pistonslap.recording"``, ``format_version = 1``)::

    /                      attrs: format, format_version, speed_rpm, load_Nm,
                                  engine, source ("simulation"|"measurement"),
                                  description (optional)
    /channels/<name>       1-D float dataset; attrs fs (Hz), unit (SI), quantity,
                           and cylinder (1..n) or location where they apply
    /truth                 what a simulation knows about itself (clearances,
                           physics parameters, seed): nested groups/attrs/datasets.
                           Diagnosis code never reads it: Recording.read skips it.

Conventional channel names: ``accel`` (m/s^2), ``tacho`` (V, once per
revolution at cylinder-1 TDC), ``pressure_1`` .. ``pressure_4`` (Pa).
Acceleration and pressure in another common unit (:data:`UNIT_TO_SI`) are
converted to SI when a :class:`Channel` is made (so on reading).
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .config import PistonslapError

FORMAT = "pistonslap.recording"
FORMAT_VERSION = 1
SOURCES = ("simulation", "measurement")
QUANTITIES = ("acceleration", "tacho", "pressure", "force", "displacement", "angle",
              "velocity", "cam", "voltage", "other")


#: per quantity the diagnosis reads, accepted units -> (SI unit, factor to SI)
UNIT_TO_SI = {
    "acceleration": {"m/s^2": ("m/s^2", 1.0), "m/s2": ("m/s^2", 1.0), "m s^-2": ("m/s^2", 1.0),
                     "m s-2": ("m/s^2", 1.0), "m/s\u00b2": ("m/s^2", 1.0),
                     "g": ("m/s^2", 9.80665), "mm/s^2": ("m/s^2", 1e-3)},
    "pressure": {"Pa": ("Pa", 1.0), "kPa": ("Pa", 1e3), "MPa": ("Pa", 1e6), "bar": ("Pa", 1e5),
                 "mbar": ("Pa", 1e2), "psi": ("Pa", 6894.757293168)},
}


class RecordingError(PistonslapError):
    """A recording file or object is malformed; the message says what and where."""


@dataclass
class Channel:
    """One sampled signal.

    Parameters
    ----------
    data : ndarray, shape (n,)
        Samples in ``unit``.
    fs : float
        Sampling frequency in Hz.
    unit : str
        SI unit, e.g. ``"m/s^2"``, ``"V"``, ``"Pa"``, ``"N"``, ``"m"``, ``"rad"``, ``"deg"``.
    quantity : str
        One of :data:`QUANTITIES`.
    cylinder : int, optional
        Cylinder number (1-based) the channel belongs to.
    location : str, optional
        Free text where the sensor is, e.g. ``"block, cyl 1 major thrust"``.
    """
    data: np.ndarray
    fs: float
    unit: str
    quantity: str
    cylinder: int | None = None
    location: str | None = None

    def __post_init__(self):
        self.data = np.asarray(self.data, dtype=float)
        # held in SI: a file from another chain may say g or bar; convert once, here
        to_si = UNIT_TO_SI.get(self.quantity, {}).get(self.unit)
        if to_si is not None and to_si[1] != 1.0:
            self.data = self.data * to_si[1]
        if to_si is not None:
            self.unit = to_si[0]

    @property
    def duration_s(self) -> float:
        return self.data.size / self.fs

    @property
    def time_s(self) -> np.ndarray:
        return np.arange(self.data.size) / self.fs


def _check_channel(name: str, ch: Channel, where: str) -> None:
    if ch.data.ndim != 1:
        raise RecordingError(f"{where}: channel '{name}' has shape {ch.data.shape}; allowed: 1-D")
    if ch.data.size < 2:
        raise RecordingError(f"{where}: channel '{name}' has {ch.data.size} samples; allowed: >= 2")
    if not (isinstance(ch.fs, (int, float, np.floating, np.integer)) and math.isfinite(ch.fs) and ch.fs > 0):
        raise RecordingError(f"{where}: channel '{name}' fs = {ch.fs!r}; allowed: a finite number > 0 (Hz)")
    if not isinstance(ch.unit, str) or not ch.unit:
        raise RecordingError(f"{where}: channel '{name}' unit = {ch.unit!r}; allowed: a non-empty SI unit string")
    if ch.quantity in UNIT_TO_SI and ch.unit not in UNIT_TO_SI[ch.quantity]:
        raise RecordingError(f"{where}: channel '{name}' ({ch.quantity}) unit = {ch.unit!r}; allowed: "
                             + ", ".join(UNIT_TO_SI[ch.quantity]) + " (converted to SI on reading)")
    if ch.quantity not in QUANTITIES:
        raise RecordingError(f"{where}: channel '{name}' quantity = {ch.quantity!r}; allowed: one of "
                             + ", ".join(QUANTITIES))
    bad = ~np.isfinite(ch.data)
    if bad.any():
        i = int(np.argmax(bad))
        raise RecordingError(f"{where}: channel '{name}' has {int(bad.sum())} NaN/Inf samples "
                             f"(first at index {i}); allowed: finite values only")


@dataclass
class Recording:
    """A recording at one operating point: metadata plus named channels.

    ``truth`` holds what a simulation knows about itself; it is written to
    ``/truth`` but :meth:`read` never loads it (use :func:`read_truth`, which
    only evaluation code may call).
    """
    speed_rpm: float
    load_Nm: float
    engine: str
    source: str
    channels: dict[str, Channel] = field(default_factory=dict)
    description: str = ""
    truth: dict | None = None

    def __post_init__(self):
        self.validate()

    # -- checks -------------------------------------------------------------
    def validate(self, where: str = "recording") -> None:
        for name, value in (("speed_rpm", self.speed_rpm), ("load_Nm", self.load_Nm)):
            if not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(value):
                raise RecordingError(f"{where}: {name} = {value!r}; allowed: a finite number")
        if self.speed_rpm <= 0:
            raise RecordingError(f"{where}: speed_rpm = {self.speed_rpm!r}; allowed: > 0")
        if self.source not in SOURCES:
            raise RecordingError(f"{where}: source = {self.source!r}; allowed: one of {', '.join(SOURCES)}")
        for name, ch in self.channels.items():
            _check_channel(name, ch, where)

    def __getitem__(self, name: str) -> Channel:
        try:
            return self.channels[name]
        except KeyError:
            have = ", ".join(sorted(self.channels)) or "none"
            raise RecordingError(f"recording has no channel '{name}'; channels present: {have}") from None

    def __contains__(self, name: str) -> bool:
        return name in self.channels

    def require(self, *names: str, min_duration_s: float | None = None, same_fs: bool = False) -> None:
        """Raise :class:`RecordingError` unless the named channels exist (and are long enough)."""
        for n in names:
            ch = self[n]
            if min_duration_s is not None and ch.duration_s < min_duration_s:
                raise RecordingError(f"channel '{n}' lasts {ch.duration_s:.4g} s; allowed: >= {min_duration_s:.4g} s")
        if same_fs and names:
            fs = {n: self[n].fs for n in names}
            if len(set(fs.values())) > 1:
                raise RecordingError(f"channels have different fs {fs}; allowed: the same fs")

    # -- I/O ----------------------------------------------------------------
    def write(self, path: str | os.PathLike) -> Path:
        """Write atomically: a temporary file in the same folder, then rename."""
        import h5py
        self.validate()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
        os.close(fd)
        try:
            with h5py.File(tmp, "w") as f:
                f.attrs["format"] = FORMAT
                f.attrs["format_version"] = FORMAT_VERSION
                f.attrs["speed_rpm"] = float(self.speed_rpm)
                f.attrs["load_Nm"] = float(self.load_Nm)
                f.attrs["engine"] = str(self.engine)
                f.attrs["source"] = self.source
                if self.description:
                    f.attrs["description"] = self.description
                g = f.create_group("channels")
                for name, ch in self.channels.items():
                    d = g.create_dataset(name, data=ch.data, compression="gzip", compression_opts=1,
                                         shuffle=True)
                    d.attrs["fs"] = float(ch.fs)
                    d.attrs["unit"] = ch.unit
                    d.attrs["quantity"] = ch.quantity
                    if ch.cylinder is not None:
                        d.attrs["cylinder"] = int(ch.cylinder)
                    if ch.location is not None:
                        d.attrs["location"] = ch.location
                if self.truth is not None:
                    _write_tree(f.create_group("truth"), self.truth)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        return path

    @classmethod
    def read(cls, path: str | os.PathLike, channels: list[str] | None = None) -> "Recording":
        """Read and check a recording; ``/truth`` is never loaded.

        Parameters
        ----------
        channels : list of str, optional
            Read only these channels (all when omitted); a missing one is an error.
        """
        import h5py
        path = Path(path)
        where = str(path)
        if not path.is_file():
            raise RecordingError(f"{where}: no such file")
        try:
            f = h5py.File(path, "r")
        except OSError as e:
            raise RecordingError(f"{where}: not an HDF5 file ({e})") from None
        with f:
            a = f.attrs
            fmt = _attr_str(a.get("format"))
            if fmt != FORMAT:
                raise RecordingError(f"{where}: attribute format = {fmt!r}; allowed: {FORMAT!r}")
            ver = a.get("format_version")
            if ver is None or _attr_int(ver, f"{where}: format_version") != FORMAT_VERSION:
                raise RecordingError(f"{where}: format_version = {_scalar(ver)!r}; allowed: {FORMAT_VERSION}")
            for key in ("speed_rpm", "load_Nm", "engine", "source"):
                if key not in a:
                    raise RecordingError(f"{where}: root attribute '{key}' is missing")
            if "channels" not in f:
                raise RecordingError(f"{where}: group /channels is missing")
            g = f["channels"]
            names = list(g.keys()) if channels is None else channels
            chans = {}
            for n in names:
                if n not in g:
                    have = ", ".join(sorted(g.keys())) or "none"
                    raise RecordingError(f"{where}: channel '{n}' is missing; channels present: {have}")
                chans[n] = _read_channel(g[n], f"{where}: channel '{n}'")
            rec = cls.__new__(cls)
            rec.speed_rpm = _attr_number(a["speed_rpm"], f"{where}: speed_rpm", "a finite number (rpm)")
            rec.load_Nm = _attr_number(a["load_Nm"], f"{where}: load_Nm", "a finite number (N m)")
            rec.engine = _attr_str(a["engine"])
            rec.source = _attr_str(a["source"])
            rec.description = _attr_str(a.get("description", ""))
            rec.channels = chans
            rec.truth = None
        rec.validate(where)
        return rec


def read_truth(path: str | os.PathLike) -> dict:
    """The ``/truth`` group of a recording as a nested dict ({} when absent).

    Only evaluation code (rig scoring, benchmarks) may call this; training and
    diagnosis code must not.
    """
    import h5py
    with h5py.File(path, "r") as f:
        return _read_tree(f["truth"]) if "truth" in f else {}


def _read_channel(d, where: str) -> Channel:
    """One ``/channels/<name>`` dataset as a :class:`Channel`; ``where`` names it in errors."""
    import h5py
    if not isinstance(d, h5py.Dataset):
        raise RecordingError(f"{where} is an HDF5 group; allowed: a 1-D numeric dataset")
    for key in ("fs", "unit", "quantity"):
        if key not in d.attrs:
            raise RecordingError(f"{where} has no attribute '{key}'")
    if d.dtype.kind not in "iuf":
        raise RecordingError(f"{where} has dtype {d.dtype}; allowed: real integer or float samples")
    data = np.asarray(d[...], dtype=float)
    # MATLAB and other column-major writers store a vector as (n, 1) or (1, n)
    if data.ndim == 2 and 1 in data.shape:
        data = data.reshape(-1)
    cyl = d.attrs.get("cylinder")
    loc = d.attrs.get("location")
    return Channel(data, _attr_number(d.attrs["fs"], f"{where} fs", "a finite number > 0 (Hz)"),
                   _attr_str(d.attrs["unit"]), _attr_str(d.attrs["quantity"]),
                   None if cyl is None else _attr_int(cyl, f"{where} cylinder", "an integer >= 1"),
                   None if loc is None else _attr_str(loc))


def _scalar(v):
    """An attribute's value with one-element arrays unwrapped (how some writers store scalars)."""
    if isinstance(v, np.ndarray) and v.size == 1:
        v = v.reshape(-1)[0]
    if isinstance(v, np.generic):
        v = v.item()
    return v


def _attr_str(v) -> str:
    v = _scalar(v)
    if isinstance(v, bytes):
        return v.decode(errors="replace")
    return str(v) if v is not None else ""


def _attr_number(v, what: str, allowed: str = "a finite number") -> float:
    """A numeric attribute (a number, a numeric string or a one-element array) as float."""
    v = _scalar(v)
    if isinstance(v, bytes):
        v = v.decode(errors="replace")
    try:
        if isinstance(v, bool):
            raise TypeError
        x = float(v.strip() if isinstance(v, str) else v)
    except (TypeError, ValueError):
        raise RecordingError(f"{what} = {v!r}; allowed: {allowed}") from None
    if not math.isfinite(x):
        raise RecordingError(f"{what} = {v!r}; allowed: {allowed}")
    return x


def _attr_int(v, what: str, allowed: str = "an integer") -> int:
    x = _attr_number(v, what, allowed)
    if x != int(x):
        raise RecordingError(f"{what} = {_scalar(v)!r}; allowed: {allowed}")
    return int(x)


def _write_tree(g, tree: Mapping[str, Any]) -> None:
    for k, v in tree.items():
        k = str(k)
        if isinstance(v, Mapping):
            _write_tree(g.create_group(k), v)
        elif isinstance(v, np.ndarray) and v.size > 16:
            g.create_dataset(k, data=v)
        elif v is None:  # JSON null, flagged so that the string "null" stays a string
            g.attrs[k] = "null"
            g.attrs[k + "__json"] = True
        elif isinstance(v, (list, tuple, dict)) or isinstance(v, np.ndarray):
            g.attrs[k] = json.dumps(np.asarray(v).tolist() if isinstance(v, np.ndarray) else v)
            g.attrs[k + "__json"] = True
        else:
            g.attrs[k] = v


def _read_tree(g) -> dict:
    out: dict[str, Any] = {}
    for k, v in g.attrs.items():
        if k.endswith("__json"):
            continue
        if g.attrs.get(k + "__json", False):
            out[k] = json.loads(_attr_str(v))
        elif isinstance(v, (bytes, str)):
            out[k] = _attr_str(v)
        elif isinstance(v, np.generic):
            out[k] = v.item()
        else:
            out[k] = v
    for k, item in g.items():
        out[k] = _read_tree(item) if hasattr(item, "keys") else np.asarray(item[...])
    return out
