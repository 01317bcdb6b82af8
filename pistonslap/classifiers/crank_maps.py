"""The training recordings' crank-window maps: which TDC fires, and a second opinion on the cylinder.

The training study's recordings know their crank angle. Each is kept here as a
crank-window x band map of its vibration (the filter bank of
:func:`pistonslap.explain.features.align`: log mean squared envelope in 10-deg
windows of five octave bands), with the cylinder that slaps in it (0: none).
A recording is compared with the maps at the nearest trained operating point,
with a gain per band removed (sensor and transfer path). Two uses:

**Which TDC fires.** A once-per-revolution tacho marks both of cylinder 1's
TDCs. Without ``pressure_1`` or a ``cam`` channel the signal chain guesses the
firing one from the vibration (:func:`pistonslap.signal.tacho.firing_pulses`),
and a wrong guess moves the cycle by 360 deg: the located cylinder becomes its
twin. The recording is mapped starting at either TDC and the start whose
nearest training map is nearer wins (:meth:`CrankMapReference.choose`).
Measured with pressure removed and the default run's 100 training maps
(session 16): the virtual rig's 88 recordings 84 right (the vibration's guess
77), 24 at untrained operating points 24 (23), the explain benchmark's 200
(a block modelled otherwise, other physics) 193 (170); 10 of the 11 wrong had a lead under
:data:`UNCERTAIN_LEAD`.

**A second opinion on the diagnosis.** Whether the nearest map holds slap,
and the cylinder of the nearest slap map (:meth:`CrankMapReference.match`),
beside MLP1's and the PNN's answers: a nearest-neighbour classifier trained on
the same simulations, on other features (the whole cycle in five bands, where
MLP1 and the PNN read harmonics of one band). Leaving each training recording
out (at an operating point the others of its cylinder and clearance are
then the other clearance), the nearest map tells slap from normal in 90 of
100 and names the cylinder in 66 of 72 slap cases; on the virtual rig (the
training's mesh, walls 11-13 % off) 61 of 61 and 40 of 40. But it is an absolute
reading of the training's own block and sensor: of the explain benchmark's 200
normal-clearance recordings (a block modelled otherwise: first-order mesh, 6 kHz
reduction) it called 86 slap, where MLP1 called 8. The stroke
choice above compares two starts against the same maps and holds there.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CrankMapReference", "StrokeChoice", "MapMatch", "crank_band_map", "UNCERTAIN_LEAD"]

#: relative lead of the nearer start under which the choice is called uncertain (10 of the
#: 11 wrong choices measured had leads of 0.4-6 %; 37 of 312 choices fall under it)
UNCERTAIN_LEAD = 0.10
_TINY = 1e-30


def _spec():
    from ..explain.features import FeatureSpec
    return FeatureSpec()


#: engine cycles a map is made from at most (a cycle mean; a 60 s recording at 1500 rpm holds
#: 750: 1.5 s per map from all, 0.19 s from the first 32)
MAX_MAP_CYCLES = 32


def _first_cycles(rec, n_cycles: int):
    """``rec`` cut to its first ``n_cycles`` engine cycles (plus two revolutions), if longer."""
    from dataclasses import replace
    keep_s = (n_cycles + 1) * 120.0 / float(rec.speed_rpm)
    chans = {k: (replace(c, data=c.data[:int(keep_s * c.fs)]) if c.data.size > keep_s * c.fs else c)
             for k, c in rec.channels.items()}
    return replace(rec, channels=chans, truth=None)


def crank_band_map(rec, *, other_stroke: bool = False) -> np.ndarray:
    """Log cycle-mean energy per band and crank window of a recording's ``accel``.

    Made from the first :data:`MAX_MAP_CYCLES` engine cycles.

    Parameters
    ----------
    rec : pistonslap.recording.Recording
        ``accel`` and ``tacho`` (or a ``crank_angle`` channel).
    other_stroke : bool
        Cycles from the other of cylinder 1's two TDCs than the firing choice.

    Returns
    -------
    ndarray, shape (n_bands, n_windows)
        ln of the mean squared envelope ((m/s^2)^2) in each 10-deg window.
    """
    from ..explain.features import align
    return np.log(align(_first_cycles(rec, MAX_MAP_CYCLES), _spec(), other_stroke=other_stroke).mean_energy
                  + _TINY)


def _distance(a: np.ndarray, b: np.ndarray) -> float:
    """Squared distance of two maps with a gain per band removed (bands both carry)."""
    n = min(a.shape[0], b.shape[0])
    d = a[:n] - b[:n]
    d = d - d.mean(axis=1, keepdims=True)
    return float(np.sum(d ** 2))


@dataclass
class StrokeChoice:
    """Outcome of :meth:`CrankMapReference.choose`.

    Attributes
    ----------
    other : bool
        True: the cycles start one revolution after the vibration's guess.
    distance : float
        Distance of the chosen start's map to its nearest training map.
    distance_other : float
        The same for the start not chosen.
    point : (float, float)
        Trained operating point (rpm, N m) whose maps were compared.
    """
    other: bool
    distance: float
    distance_other: float
    point: tuple
    #: :func:`crank_band_map` of the recording from the chosen start
    crank_map: np.ndarray | None = None

    @property
    def lead(self) -> float:
        """Relative lead of the chosen start, (other - chosen) / chosen."""
        return (self.distance_other - self.distance) / max(self.distance, _TINY)

    @property
    def uncertain(self) -> bool:
        return self.lead < UNCERTAIN_LEAD


@dataclass
class MapMatch:
    """Outcome of :meth:`CrankMapReference.match`: the nearest training maps.

    Attributes
    ----------
    cylinder : int
        What the nearest map of all holds: the cylinder that slaps, 0 for none.
    distance_normal, distance_slap : float
        The nearest map without slap, and with it (inf when there is none).
    slap_cylinder : int
        The cylinder of the nearest slap map (0 when there is none).
    distance_other_cylinder : float
        The nearest slap map of another cylinder than ``slap_cylinder`` (inf: none).
    point : (float, float)
        Trained operating point (rpm, N m) whose maps were compared.
    """
    cylinder: int
    distance_normal: float
    distance_slap: float
    slap_cylinder: int
    distance_other_cylinder: float
    point: tuple


@dataclass
class CrankMapReference:
    """Crank-window x band maps of the training recordings, per operating point.

    Attributes
    ----------
    points : ndarray, shape (m, 2)
        Trained operating points (rpm, N m).
    maps : ndarray, shape (n, n_bands, n_windows)
        :func:`crank_band_map` of each training recording.
    point_index : ndarray of int, shape (n,)
        Row of ``points`` each map belongs to.
    cylinder : ndarray of int, shape (n,), optional
        The cylinder that slaps in each recording, 0 for none.
    """
    points: np.ndarray
    maps: np.ndarray
    point_index: np.ndarray
    cylinder: np.ndarray | None = None

    @classmethod
    def from_recordings(cls, recordings, cylinders=None, progress=None) -> "CrankMapReference":
        """Maps of recordings that know their crank angle (simulations).

        ``cylinders``: per recording the cylinder that slaps in it (0: none), optional.
        """
        from ..explain.features import align
        from ..signal.tacho import firing_guessed
        maps, pts = [], []
        for k, rec in enumerate(recordings):
            a = align(_first_cycles(rec, MAX_MAP_CYCLES), _spec())
            if firing_guessed(a.firing_method):
                raise ValueError(f"crank maps: recording {k + 1} does not know its firing TDC "
                                 "(no crank_angle, pressure_1 or cam channel)")
            maps.append(np.log(a.mean_energy + _TINY))
            pts.append((round(float(rec.speed_rpm)), round(float(rec.load_Nm), 1)))
            if progress and (k + 1) % 50 == 0:
                progress(f"crank maps: {k + 1} recordings")
        if not maps:
            raise ValueError("crank maps: no recordings")
        upts, idx = np.unique(np.array(pts, dtype=float), axis=0, return_inverse=True)
        cyl = None
        if cylinders is not None:
            cyl = np.asarray(list(cylinders), dtype=int)
            if cyl.shape != (len(maps),):
                raise ValueError(f"crank maps: {cyl.size} cylinders for {len(maps)} recordings")
        return cls(points=upts, maps=np.stack(maps), point_index=np.asarray(idx).ravel(), cylinder=cyl)

    def nearest_point(self, speed_rpm: float, load_Nm: float) -> int:
        """Index of the trained point nearest in speed and load, each scaled by its trained span."""
        span = np.ptp(self.points, axis=0)
        span = np.where(span > 0, span, 1.0)
        d = (((self.points - [speed_rpm, load_Nm]) / span) ** 2).sum(axis=1)
        return int(np.argmin(d))

    def choose(self, rec) -> StrokeChoice:
        """Pick the TDC that starts ``rec``'s cycles (a recording whose firing stroke is guessed)."""
        i = self.nearest_point(rec.speed_rpm, rec.load_Nm)
        ref = self.maps[self.point_index == i]
        maps = [crank_band_map(rec, other_stroke=o) for o in (False, True)]
        d = [min(_distance(L, m) for m in ref) for L in maps]
        other = d[1] < d[0]
        return StrokeChoice(other=bool(other), distance=min(d), distance_other=max(d),
                            point=(float(self.points[i, 0]), float(self.points[i, 1])),
                            crank_map=maps[int(other)])

    def match(self, crank_map: np.ndarray, speed_rpm: float, load_Nm: float) -> MapMatch | None:
        """The training maps nearest ``crank_map`` (:func:`crank_band_map` of a recording whose
        stroke is known or chosen) at the nearest trained point; None without cylinder labels."""
        if self.cylinder is None:
            return None
        i = self.nearest_point(speed_rpm, load_Nm)
        rows = np.flatnonzero(self.point_index == i)
        d = np.array([_distance(crank_map, self.maps[j]) for j in rows])
        cyl = self.cylinder[rows]

        def low(m):
            return float(d[m].min()) if m.any() else float("inf")
        slap = cyl > 0
        sc = int(cyl[slap][np.argmin(d[slap])]) if slap.any() else 0
        return MapMatch(cylinder=int(cyl[np.argmin(d)]), distance_normal=low(~slap),
                        distance_slap=low(slap), slap_cylinder=sc,
                        distance_other_cylinder=low(slap & (cyl != sc)),
                        point=(float(self.points[i, 0]), float(self.points[i, 1])))

    def arrays(self) -> dict:
        """For :meth:`DiagnosisPipeline.save`."""
        out = {"points": self.points, "maps": self.maps, "index": self.point_index}
        if self.cylinder is not None:
            out["cylinder"] = self.cylinder
        return out

    @classmethod
    def from_arrays(cls, a: dict) -> "CrankMapReference":
        ref = cls(points=np.asarray(a["points"], float), maps=np.asarray(a["maps"], float),
                  point_index=np.asarray(a["index"], int),
                  cylinder=np.asarray(a["cylinder"], int) if "cylinder" in a else None)
        n = ref.maps.shape[0] if ref.maps.ndim == 3 else -1
        if n < 1 or ref.point_index.shape != (n,) or ref.points.shape[1:] != (2,) \
                or ref.point_index.max(initial=0) >= len(ref.points) \
                or (ref.cylinder is not None and ref.cylinder.shape != (n,)):
            raise ValueError("crank-map arrays do not match")
        return ref
