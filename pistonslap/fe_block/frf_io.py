"""Read and write measured FRFs: UFF-58 (via pyuff) and the project's HDF5 layout.

An FRF set is ``(freq_hz (n_f,), frf (n_f, n_out) complex accelerance m/s^2/N,
meta)`` for one input (reference) and ``n_out`` responses; ``meta`` holds
``points`` (n_out, 3) m and ``axes`` (n_out, 3) where known.

HDF5 layout: datasets ``freq_hz``, ``frf`` (complex), optional ``points``,
``axes``; attributes ``quantity='accelerance'``, ``unit='m/s^2/N'``,
``input`` (text).
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from ..config import ConfigError

_DIRS = {(1, 0, 0): 1, (0, 1, 0): 2, (0, 0, 1): 3, (-1, 0, 0): -1, (0, -1, 0): -2, (0, 0, -1): -3}
_AXES = {v: np.array(k, float) for k, v in _DIRS.items()}


def _atomic(path: Path, suffix: str):
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=suffix)
    os.close(fd)
    return tmp


def write_frf_uff(path, freq_hz, frf, axes=None, ref_node: int = 1, ref_dir: int = 1) -> None:
    """Write one UFF-58 record per response (node i+1, direction from ``axes``)."""
    import pyuff

    path = Path(path)
    frf = np.asarray(frf)
    freq_hz = np.asarray(freq_hz, float)
    df = np.diff(freq_hz)
    if not np.allclose(df, df[0], rtol=1e-9):
        raise ConfigError("freq_hz", "non-uniform", "an evenly spaced frequency axis for UFF-58")
    tmp = _atomic(path, ".tmp.uff")
    try:
        os.remove(tmp)
        uf = pyuff.UFF(tmp)
        sets = []
        for i in range(frf.shape[1]):
            ax = (1, 0, 0) if axes is None else tuple(int(round(a)) for a in axes[i])
            sets.append(pyuff.prepare_58(
                func_type=4, rsp_node=i + 1, rsp_dir=_DIRS.get(ax, 1), ref_node=ref_node, ref_dir=ref_dir,
                data=frf[:, i].astype(complex), x=freq_hz, id1="pistonslap accelerance",
                rsp_ent_name="block", ref_ent_name="block", abscissa_spacing=1,
                abscissa_spec_data_type=18, ordinate_spec_data_type=12, orddenom_spec_data_type=13))
        uf.write_sets(sets, mode="add")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def read_frf_uff(path):
    """Read all type-58 FRF records of a UFF file (same frequency axis) -> (freq_hz, frf, meta)."""
    import pyuff

    path = Path(path)
    if not path.is_file():
        raise ConfigError("frf file", str(path), "an existing UFF file")
    uf = pyuff.UFF(str(path))
    recs = [r for r in uf.read_sets() if isinstance(r, dict) and r.get("type") == 58]
    if not recs:
        raise ConfigError("frf file", str(path), "a UFF file with type-58 records")
    freq = np.asarray(recs[0]["x"], float)
    frf = np.column_stack([np.asarray(r["data"], complex) for r in recs])
    axes = np.array([_AXES.get(int(r.get("rsp_dir", 1)), np.array([1.0, 0, 0])) for r in recs])
    return freq, frf, dict(axes=axes, nodes=[int(r.get("rsp_node", i + 1)) for i, r in enumerate(recs)])


def write_frf_hdf5(path, freq_hz, frf, points=None, axes=None, input_desc: str = "") -> None:
    import h5py

    path = Path(path)
    tmp = _atomic(path, ".tmp.h5")
    try:
        with h5py.File(tmp, "w") as h:
            h["freq_hz"] = np.asarray(freq_hz, float)
            h["frf"] = np.asarray(frf, complex)
            if points is not None:
                h["points"] = np.asarray(points, float)
            if axes is not None:
                h["axes"] = np.asarray(axes, float)
            h.attrs["quantity"] = "accelerance"
            h.attrs["unit"] = "m/s^2/N"
            h.attrs["input"] = input_desc
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def read_frf_hdf5(path):
    import h5py

    path = Path(path)
    if not path.is_file():
        raise ConfigError("frf file", str(path), "an existing HDF5 file")
    with h5py.File(path, "r") as h:
        for k in ("freq_hz", "frf"):
            if k not in h:
                raise ConfigError(f"frf file {path}", f"no dataset '{k}'", "datasets freq_hz and frf")
        freq = h["freq_hz"][()]
        frf = h["frf"][()]
        meta = {k: h[k][()] for k in ("points", "axes") if k in h}
        meta.update({k: h.attrs[k] for k in h.attrs})
    if frf.ndim != 2 or frf.shape[0] != len(freq):
        raise ConfigError(f"frf file {path}", list(frf.shape), "frf of shape (n_freq, n_out)")
    return freq, frf, meta


def read_frf(path):
    """Dispatch on the suffix: ``.uff``/``.unv`` -> UFF-58, ``.h5``/``.hdf5`` -> HDF5."""
    suf = Path(path).suffix.lower()
    if suf in (".uff", ".unv"):
        return read_frf_uff(path)
    if suf in (".h5", ".hdf5"):
        return read_frf_hdf5(path)
    raise ConfigError("frf file", str(path), "a .uff/.unv or .h5/.hdf5 file")
