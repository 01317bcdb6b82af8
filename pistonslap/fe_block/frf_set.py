"""Multi-reference FRF sets for model updating, and their files.

:class:`FRFSet` holds accelerance FRFs ``H[f, o, i]`` (m/s^2/N) of ``n_out``
response DOFs to ``n_in`` reference (force) DOFs, with each DOF's point
(m, global engine frame, see :mod:`.interface`) and measuring direction.

Formats
-------
* UFF-58 (universal file, ASCII), through ``pyuff``: a dataset 15 with the
  points, then one dataset 58 (function type 4, FRF) per response/reference
  pair. Directions must lie along a global axis (UFF codes +-1..3).
* The project's HDF5 (``.h5``): group ``/frf`` with ``freq_hz`` (n_f,),
  ``H`` (n_f, n_out, n_in) complex, ``response_points`` / ``reference_points``
  (n, 3) m, ``response_dirs`` / ``reference_dirs`` (n, 3), ``response_names``
  / ``reference_names``; attributes ``quantity = "accelerance"``,
  ``unit``, ``format_version``, ``description``.

Writers are atomic (temporary file in the target directory, then ``os.replace``).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..config import ConfigError, PistonslapError

FORMAT_VERSION = 1


class FRFFileError(PistonslapError):
    """An FRF file that cannot be read or does not hold what the updating needs."""


@dataclass
class FRFSet:
    """Accelerance FRFs on a wireframe of points.

    Attributes
    ----------
    freq_hz : (n_f,) increasing, Hz
    H : (n_f, n_out, n_in) complex, m/s^2 per N
    response_points, reference_points : (n_out, 3), (n_in, 3) m
    response_dirs, reference_dirs : unit vectors, same shapes
    response_names, reference_names : labels
    description : free text
    """
    freq_hz: np.ndarray
    H: np.ndarray
    response_points: np.ndarray
    response_dirs: np.ndarray
    reference_points: np.ndarray
    reference_dirs: np.ndarray
    response_names: list = field(default_factory=list)
    reference_names: list = field(default_factory=list)
    description: str = ""

    def __post_init__(self):
        self.freq_hz = np.asarray(self.freq_hz, float)
        self.H = np.asarray(self.H, complex)
        f = self.freq_hz
        if f.ndim != 1 or len(f) < 8:
            raise ConfigError("freq_hz", f.shape, "a 1-D array of at least 8 frequencies")
        if not np.all(np.isfinite(f)) or np.any(np.diff(f) <= 0) or f[0] < 0:
            raise ConfigError("freq_hz", f"[{f[0]}..{f[-1]}]", "finite, >= 0, strictly increasing")
        if self.H.ndim != 3 or self.H.shape[0] != len(f):
            raise ConfigError("H", self.H.shape, f"(n_freq={len(f)}, n_out, n_in)")
        if not np.all(np.isfinite(self.H)):
            raise ConfigError("H", "non-finite values", "finite complex FRF values")
        n_out, n_in = self.H.shape[1:]
        for name, n in (("response", n_out), ("reference", n_in)):
            for what in ("points", "dirs"):
                a = np.asarray(getattr(self, f"{name}_{what}"), float)
                a = a.reshape(-1, 3) if a.size else np.zeros((0, 3))
                if a.shape != (n, 3) or not np.all(np.isfinite(a)):
                    raise ConfigError(f"{name}_{what}", a.shape, f"({n}, 3) finite values")
                if what == "dirs":
                    nrm = np.linalg.norm(a, axis=1)
                    if np.any(nrm == 0):
                        raise ConfigError(f"{name}_dirs", a.tolist(), "non-zero direction vectors")
                    a = a / nrm[:, None]
                setattr(self, f"{name}_{what}", a)
            names = list(getattr(self, f"{name}_names")) or [f"{name[:3]}{k + 1}" for k in range(n)]
            if len(names) != n:
                raise ConfigError(f"{name}_names", names, f"{n} names")
            setattr(self, f"{name}_names", [str(s) for s in names])

    @property
    def n_out(self) -> int:
        return self.H.shape[1]

    @property
    def n_in(self) -> int:
        return self.H.shape[2]


def merge_references(sets: list) -> FRFSet:
    """One set from several files that share the responses and frequency axis
    (e.g. one file per shaker position): references are concatenated."""
    if not sets:
        raise ConfigError("FRF_FILE", [], "at least one FRF file")
    a = sets[0]
    for k, b in enumerate(sets[1:], 1):
        if len(b.freq_hz) != len(a.freq_hz) or not np.allclose(b.freq_hz, a.freq_hz):
            raise ConfigError(f"FRF_FILE[{k}]", "frequency axis", "the same lines as the first file")
        if b.n_out != a.n_out or not np.allclose(b.response_points, a.response_points, atol=1e-6):
            raise ConfigError(f"FRF_FILE[{k}]", "response points", "the same responses as the first file")
    if len(sets) == 1:
        return a
    return FRFSet(a.freq_hz, np.concatenate([s.H for s in sets], axis=2), a.response_points,
                  a.response_dirs, np.vstack([s.reference_points for s in sets]),
                  np.vstack([s.reference_dirs for s in sets]), a.response_names,
                  sum((s.reference_names for s in sets), []), a.description)


# ----------------------------------------------------------------------------- HDF5

def write_frf_set_hdf5(path, frf: FRFSet) -> Path:
    import h5py

    path = Path(path)
    with atomic_path(path, suffix=".tmp.h5") as tmp, h5py.File(tmp, "w") as h:
        g = h.create_group("frf")
        g.attrs["quantity"] = "accelerance"
        g.attrs["unit"] = "m/s^2/N"
        g.attrs["format_version"] = FORMAT_VERSION
        g.attrs["description"] = frf.description
        g["freq_hz"] = frf.freq_hz
        g["H"] = frf.H
        for name in ("response", "reference"):
            g[f"{name}_points"] = getattr(frf, f"{name}_points")
            g[f"{name}_dirs"] = getattr(frf, f"{name}_dirs")
            g[f"{name}_names"] = np.array(getattr(frf, f"{name}_names"), dtype="S")
    return path


def read_frf_set_hdf5(path) -> FRFSet:
    import h5py

    path = Path(path)
    if not path.is_file():
        raise FRFFileError(f"{path}: no such file")
    try:
        h = h5py.File(path, "r")
    except OSError as e:
        raise FRFFileError(f"{path}: not a readable HDF5 file ({e})") from None
    with h:
        if "frf" not in h or not hasattr(h["frf"], "keys"):
            raise FRFFileError(f"{path}: no /frf group (not a pistonslap multi-reference FRF file)")
        g = h["frf"]
        q = g.attrs.get("quantity", "")
        q = q.decode() if isinstance(q, bytes) else str(q)
        if q != "accelerance":
            raise FRFFileError(f"{path}: /frf quantity is {q!r}, expected 'accelerance'")
        v = int(g.attrs.get("format_version", -1))
        if v != FORMAT_VERSION:
            raise FRFFileError(f"{path}: FRF format_version {v}, this reader knows {FORMAT_VERSION}")
        need = ["freq_hz", "H"] + [f"{n}_{w}" for n in ("response", "reference")
                                   for w in ("points", "dirs", "names")]
        missing = [k for k in need if k not in g]
        if missing:
            raise FRFFileError(f"{path}: /frf lacks {', '.join(missing)}")
        d = {k: g[k][()] for k in need}
        desc = g.attrs.get("description", "")
    names = {k: [s.decode() if isinstance(s, bytes) else str(s) for s in d[k]]
             for k in ("response_names", "reference_names")}
    try:
        return FRFSet(d["freq_hz"], d["H"], d["response_points"], d["response_dirs"],
                      d["reference_points"], d["reference_dirs"], names["response_names"],
                      names["reference_names"], desc.decode() if isinstance(desc, bytes) else str(desc))
    except ConfigError as e:
        raise FRFFileError(f"{path}: {e}") from None


# ----------------------------------------------------------------------------- UFF-58

def _dir_code(d: np.ndarray, field_name: str) -> int:
    k = int(np.argmax(np.abs(d)))
    if abs(abs(d[k]) - 1.0) > 1e-6:
        raise ConfigError(field_name, np.round(d, 4).tolist(), "a direction along a global axis (UFF-58)")
    return int(np.sign(d[k]) * (k + 1))


def _code_dir(code: int) -> np.ndarray:
    if int(code) == 0 or abs(int(code)) > 3:
        raise FRFFileError(f"UFF direction code {code}: only translations +-1..3 are supported")
    d = np.zeros(3)
    d[abs(int(code)) - 1] = np.sign(code)
    return d


def write_frf_set_uff(path, frf: FRFSet) -> Path:
    """ASCII UFF: dataset 15 (response nodes 1..n_out, then references at new points) and 58s."""
    import pyuff

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pts = [p for p in frf.response_points]
    ref_ids = []
    for p in frf.reference_points:  # a reference at a response point reuses its node
        d = np.linalg.norm(np.asarray(pts) - p, axis=1)
        if d.min() < 1e-9:
            ref_ids.append(int(np.argmin(d)) + 1)
        else:
            pts.append(p)
            ref_ids.append(len(pts))
    pts = np.asarray(pts)
    n = len(pts)
    sets = [pyuff.prepare_15(node_nums=list(range(1, n + 1)), def_cs=[0] * n, disp_cs=[0] * n,
                             color=[1] * n, x=pts[:, 0].tolist(), y=pts[:, 1].tolist(), z=pts[:, 2].tolist())]
    for i in range(frf.n_in):
        ref_dir = _dir_code(frf.reference_dirs[i], f"reference_dirs[{i}]")
        for o in range(frf.n_out):
            rsp_dir = _dir_code(frf.response_dirs[o], f"response_dirs[{o}]")
            sets.append(pyuff.prepare_58(
                func_type=4, rsp_node=o + 1, rsp_dir=rsp_dir, ref_node=ref_ids[i], ref_dir=ref_dir,
                data=frf.H[:, o, i], x=frf.freq_hz,
                # entity names are fixed 10-character fields: full names go in id1
                id1=f"{frf.response_names[o]}|{frf.reference_names[i]}"[:80],
                id2=(frf.description or "pistonslap FRF")[:80], rsp_ent_name=frf.response_names[o][:10],
                ref_ent_name=frf.reference_names[i][:10], abscissa_spacing=0,
                abscissa_spec_data_type=18, ordinate_spec_data_type=12, orddenom_spec_data_type=13))
    with atomic_path(path, suffix=".tmp.uff") as tmp:
        os.remove(tmp)  # pyuff appends to an existing file: start from none
        pyuff.UFF(str(tmp)).write_sets(sets, mode="add")
    return path


def read_frf_set_uff(path) -> FRFSet:
    """Every FRF (dataset 58, function type 4) of a UFF file as one :class:`FRFSet`.

    Response/reference DOFs are (node, direction) pairs; the FRF matrix must be
    complete on one frequency axis. Coordinates (m) from dataset 15 or 2411.
    """
    import pyuff

    path = Path(path)
    if not path.is_file():
        raise FRFFileError(f"{path}: no such file")
    try:
        sets = pyuff.UFF(str(path)).read_sets()
    except Exception as e:  # pyuff raises bare Exceptions on malformed files
        raise FRFFileError(f"{path}: not a readable universal file ({e})") from None
    if isinstance(sets, dict):
        sets = [sets]
    coords = {}
    for s in sets:
        if s.get("type") in (15, 2411):
            for nn, x, y, z in zip(s["node_nums"], s["x"], s["y"], s["z"]):
                coords[int(nn)] = np.array([x, y, z], float)
    frfs = [s for s in sets if s.get("type") == 58 and int(s.get("func_type", 0)) == 4]
    if not frfs:
        raise FRFFileError(f"{path}: no FRF datasets (type 58, function type 4)")
    x = np.asarray(frfs[0]["x"], float)
    rsp, ref = [], []
    for s in frfs:
        if len(s["x"]) != len(x) or not np.allclose(s["x"], x, rtol=1e-9, atol=1e-9):
            raise FRFFileError(f"{path}: FRFs on different frequency axes")
        for lst, key in ((rsp, (int(s["rsp_node"]), int(s["rsp_dir"]))),
                         (ref, (int(s["ref_node"]), int(s["ref_dir"])))):
            if key not in lst:
                lst.append(key)
    H = np.full((len(x), len(rsp), len(ref)), np.nan, complex)
    names_o, names_i = [""] * len(rsp), [""] * len(ref)
    for s in frfs:
        o = rsp.index((int(s["rsp_node"]), int(s["rsp_dir"])))
        i = ref.index((int(s["ref_node"]), int(s["ref_dir"])))
        H[:, o, i] = np.asarray(s["data"], complex)
        id1 = str(s.get("id1", "")).strip().split("|")
        if len(id1) == 2 and all(id1):  # written by write_frf_set_uff
            names_o[o], names_i[i] = id1
        else:
            names_o[o] = str(s.get("rsp_ent_name", "")).strip() or f"{rsp[o][0]}:{rsp[o][1]:+d}"
            names_i[i] = str(s.get("ref_ent_name", "")).strip() or f"{ref[i][0]}:{ref[i][1]:+d}"
    if np.isnan(H.real).any():
        raise FRFFileError(f"{path}: incomplete FRF matrix ({len(frfs)} FRFs for "
                           f"{len(rsp)} responses x {len(ref)} references)")
    missing = sorted({nn for nn, _ in rsp + ref if nn not in coords})
    if missing:
        raise FRFFileError(f"{path}: no coordinates (dataset 15) for nodes {missing}")
    try:
        return FRFSet(x, H, [coords[nn] for nn, _ in rsp], [_code_dir(d) for _, d in rsp],
                      [coords[nn] for nn, _ in ref], [_code_dir(d) for _, d in ref], names_o, names_i,
                      str(frfs[0].get("id2", "")).strip())
    except ConfigError as e:
        raise FRFFileError(f"{path}: {e}") from None


def read_frf_set(path) -> FRFSet:
    """By suffix: ``.h5``/``.hdf5`` (project format) or ``.uff``/``.unv`` (UFF-58)."""
    p = Path(path)
    suf = p.suffix.lower()
    if suf in (".h5", ".hdf5"):
        return read_frf_set_hdf5(p)
    if suf in (".uff", ".unv"):
        return read_frf_set_uff(p)
    raise ConfigError("FRF_FILE", str(p), "a .h5/.hdf5 (pistonslap) or .uff/.unv (UFF-58) file")


def write_frf_set(path, frf: FRFSet) -> Path:
    suf = Path(path).suffix.lower()
    if suf in (".h5", ".hdf5"):
        return write_frf_set_hdf5(path, frf)
    if suf in (".uff", ".unv"):
        return write_frf_set_uff(path, frf)
    raise ConfigError("path", str(path), "a .h5/.hdf5 or .uff/.unv file name")
