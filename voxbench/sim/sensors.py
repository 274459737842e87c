"""Spinning LIDAR models: beam tables, timing, range noise, bias, dropout and beam divergence.

A :class:`LidarModel` describes a rotating multi-beam LIDAR in its own frame (x forward,
y left, z up). Laser ``l`` points at elevation ``elevations_rad[l]``; the head turns
``columns_per_turn`` firing columns per revolution at ``rotation_hz``, and in column ``c``
laser ``l`` fires at azimuth ``azimuth_of_column(c) + azimuth_offsets_rad[l]``. All
lasers of a column fire at the same instant; with ``global_shutter`` every column fires at
the sweep's start (a ray caster from a point, as the paper's MATLAB generator). Ring ``l`` is the row of the range image:
presets list their lasers from the top one down.

The measurement model (applied by :func:`voxbench.sim.lidar.simulate_scan`) for a beam
whose true range is ``r`` on a surface seen at incidence ``theta`` (angle between the beam
and the surface normal):

- reported range ``r + range_bias_m[l] + sigma * z``, ``z ~ N(0, 1)``, with
  ``sigma = range_noise_m + range_noise_per_m * r + range_noise_incidence_m * tan(min(theta, 85 deg))``;
- dropout (no return) with probability
  ``clip(dropout_prob + dropout_range_coef * r / max_range_m + dropout_incidence_coef * (1 - cos theta), 0, 1)``;
- no return outside ``[min_range_m, max_range_m]`` (true range);
- with ``subrays > 1`` each beam is ``subrays`` rays in a cone of full angle
  ``beam_divergence_rad`` (one on the axis, the rest in a sunflower pattern). Sub-ray
  ranges within ``mixed_return_window_m`` of each other form one echo whose range is
  their mean (a mixed point when they hit different surfaces, as at edges and in
  foliage); of several echoes the sensor reports one by ``return_mode``: ``"strongest"``
  (most sub-rays, nearer on a tie), ``"first"`` or ``"last"``.

``mount_height_m`` is the height of the sensor's origin above the ground plane under the
vehicle: trajectory generators use it; the simulator takes the sensor pose as given.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from voxbench import exact

LIDAR_PRESETS: tuple[str, ...] = ("hdl64e", "vlp16", "os1-128", "paper-matlab")
RETURN_MODES: tuple[str, ...] = ("strongest", "first", "last")
NOISE_DRAWS: tuple[str, ...] = ("per-return", "per-beam")

_GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


@dataclass(frozen=True, eq=False)
class LidarModel:
    """A spinning multi-beam LIDAR (immutable; make variants with :meth:`replace`).

    elevations_rad: (L,) float64, elevation of each laser, radians (up positive).
    azimuth_offsets_rad: (L,) float64, azimuth of each laser relative to its column, radians
        (default zeros).
    columns_per_turn: firing columns per revolution, C.
    rotation_hz: revolutions per second; one sweep lasts ``1 / rotation_hz`` seconds.
    min_range_m, max_range_m: returns only for true ranges in ``[min_range_m, max_range_m]``.
    range_noise_m: constant range noise standard deviation, metres.
    range_noise_per_m: noise standard deviation added per metre of range (dimensionless).
    range_noise_incidence_m: noise standard deviation added per unit ``tan(incidence)``, metres.
    range_bias_m: (L,) float64, constant range offset per laser, metres (default zeros).
    dropout_prob: probability of losing a return at normal incidence and zero range.
    dropout_range_coef: added dropout probability at ``max_range_m`` (linear in range).
    dropout_incidence_coef: added dropout probability times ``1 - cos(incidence)``.
    beam_divergence_rad: full cone angle of a beam, radians (used when ``subrays > 1``).
    subrays: rays cast per beam (1 = an ideal thin beam).
    return_mode: ``"strongest"``, ``"first"`` or ``"last"`` echo of a beam.
    mixed_return_window_m: sub-ray ranges closer than this merge into one (mixed) echo.
    mount_height_m: height of the sensor origin above the ground, metres.
    start_azimuth_rad: azimuth of column 0 (default pi: the sweep's seam is behind, as in KITTI).
    clockwise: the head turns clockwise seen from above (azimuth decreasing), as Velodynes do.
    global_shutter: every column fires at the sweep's start ``t0`` (an instantaneous scan, as
        the paper's MATLAB generator); False: column c fires at ``t0 + c / (C * rotation_hz)``.
    noise_draws: how a sweep's random draws (range noise, dropout) are assigned to beams.
        ``"per-beam"``: each beam's draws come from a counter-based generator keyed by the
        sweep's seed and the beam's index, so they do not depend on what any other beam hits:
        a sweep fired over a window of beams returns, bit for bit, the full sweep's returns in
        that window (the object families cast only the beams that can see the object), and two
        scenes that differ in geometry share their noise (common random numbers). ``"per-return"``
        (the default, the scene datasets' scheme): the i-th return of a block of columns takes
        the block generator's i-th draw, so a beam's noise depends on how many beams before it
        returned.
    name: a label (the preset's name).
    """

    elevations_rad: np.ndarray
    columns_per_turn: int
    rotation_hz: float = 10.0
    min_range_m: float = 0.5
    max_range_m: float = 120.0
    range_noise_m: float = 0.02
    range_noise_per_m: float = 0.0
    range_noise_incidence_m: float = 0.0
    azimuth_offsets_rad: np.ndarray | None = None
    range_bias_m: np.ndarray | None = None
    dropout_prob: float = 0.0
    dropout_range_coef: float = 0.0
    dropout_incidence_coef: float = 0.0
    beam_divergence_rad: float = 0.0
    subrays: int = 1
    return_mode: str = "strongest"
    mixed_return_window_m: float = 0.5
    mount_height_m: float = 1.73
    start_azimuth_rad: float = math.pi
    clockwise: bool = True
    global_shutter: bool = False
    noise_draws: str = "per-return"
    name: str = "custom"
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        def err(fname: str, msg: str) -> ValueError:
            return ValueError(f"LidarModel {self.name!r}: field {fname!r} {msg}")

        def setf(fname, value):
            object.__setattr__(self, fname, value)

        try:
            elev = np.asarray(self.elevations_rad, dtype=np.float64)
        except (TypeError, ValueError):
            raise err("elevations_rad", f"must be an array of angles in radians, got {self.elevations_rad!r}") from None
        if elev.ndim != 1 or len(elev) == 0:
            raise err("elevations_rad", f"must be a non-empty (L,) array, got shape {elev.shape}")
        if not np.all(np.isfinite(elev)) or np.any(np.abs(elev) >= math.pi / 2):
            raise err("elevations_rad", "must be finite and strictly between -pi/2 and pi/2 radians")
        elev = elev.copy()
        elev.flags.writeable = False
        setf("elevations_rad", elev)
        n = len(elev)
        for fname in ("azimuth_offsets_rad", "range_bias_m"):
            value = getattr(self, fname)
            arr = np.zeros(n) if value is None else np.asarray(value, dtype=np.float64)
            if arr.ndim == 0:
                arr = np.full(n, float(arr))
            if arr.shape != (n,):
                raise err(fname, f"must have one entry per laser, shape ({n},), got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise err(fname, "must be finite")
            arr = arr.copy()
            arr.flags.writeable = False
            setf(fname, arr)
        if np.any(np.abs(self.azimuth_offsets_rad) >= math.pi / 4):
            raise err("azimuth_offsets_rad", "must be smaller than pi/4 in magnitude")

        c = self.columns_per_turn
        if isinstance(c, bool) or not isinstance(c, (int, np.integer)) or c < 1:
            raise err("columns_per_turn", f"must be a positive integer, got {c!r}")
        setf("columns_per_turn", int(c))
        s = self.subrays
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or not 1 <= s <= 64:
            raise err("subrays", f"must be an integer from 1 to 64, got {s!r}")
        setf("subrays", int(s))

        def number(fname: str, lo: float, hi: float = math.inf, lo_open: bool = False) -> float:
            value = getattr(self, fname)
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise err(fname, f"must be a number, got {value!r}") from None
            if not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo):
                bound = f"{'>' if lo_open else '>='} {lo}" + ("" if hi == math.inf else f" and <= {hi}")
                raise err(fname, f"must be finite and {bound}, got {value!r}")
            setf(fname, v)
            return v

        number("rotation_hz", 0.0, lo_open=True)
        number("min_range_m", 0.0)
        number("max_range_m", 0.0, lo_open=True)
        if self.max_range_m <= self.min_range_m:
            raise err("max_range_m", f"must exceed min_range_m ({self.min_range_m}), got {self.max_range_m}")
        for fname in ("range_noise_m", "range_noise_per_m", "range_noise_incidence_m", "mixed_return_window_m"):
            number(fname, 0.0)
        for fname in ("dropout_prob", "dropout_range_coef", "dropout_incidence_coef"):
            number(fname, 0.0, 1.0)
        number("beam_divergence_rad", 0.0, 0.1)
        number("mount_height_m", -math.inf)
        number("start_azimuth_rad", -math.inf)
        if self.return_mode not in RETURN_MODES:
            raise err("return_mode", f"must be one of {RETURN_MODES}, got {self.return_mode!r}")
        if not isinstance(self.clockwise, (bool, np.bool_)):
            raise err("clockwise", f"must be a bool, got {self.clockwise!r}")
        setf("clockwise", bool(self.clockwise))
        if not isinstance(self.global_shutter, (bool, np.bool_)):
            raise err("global_shutter", f"must be a bool, got {self.global_shutter!r}")
        setf("global_shutter", bool(self.global_shutter))
        if self.noise_draws not in NOISE_DRAWS:
            raise err("noise_draws", f"must be one of {NOISE_DRAWS}, got {self.noise_draws!r}")

    # ---- derived quantities -------------------------------------------------------

    @property
    def n_lasers(self) -> int:
        """Number of lasers (rings), L."""
        return len(self.elevations_rad)

    @property
    def sweep_time_s(self) -> float:
        """Duration of one revolution, seconds."""
        return 1.0 / self.rotation_hz

    @property
    def firing_window_s(self) -> float:
        """Time from the first to the last column's firing, seconds (0 with a global shutter)."""
        return 0.0 if self.global_shutter else (self.columns_per_turn - 1) / (self.columns_per_turn * self.rotation_hz)

    @property
    def n_beams(self) -> int:
        """Beams per sweep, L * C."""
        return self.n_lasers * self.columns_per_turn

    def column_times_s(self, t0: float = 0.0) -> np.ndarray:
        """Firing time of each column: (C,) float64 seconds, ``t0 + c / (C * rotation_hz)``
        (all ``t0`` with a global shutter)."""
        if self.global_shutter:
            return np.full(self.columns_per_turn, float(t0))
        return t0 + np.arange(self.columns_per_turn) / (self.columns_per_turn * self.rotation_hz)

    def column_azimuths_rad(self) -> np.ndarray:
        """Azimuth of the head at each column: (C,) float64 radians, sensor frame, in (-pi, pi]."""
        step = 2.0 * math.pi / self.columns_per_turn
        az = self.start_azimuth_rad + (-step if self.clockwise else step) * np.arange(self.columns_per_turn)
        return _wrap(az)

    def beam_azimuths_rad(self) -> np.ndarray:
        """Azimuth of every beam: (C, L) float32 radians in (-pi, pi], sensor frame. Cached."""
        if "azimuth" not in self._cache:
            az = _wrap(self.column_azimuths_rad()[:, None] + self.azimuth_offsets_rad[None, :])
            self._cache["azimuth"] = _readonly(az.astype(np.float32))
        return self._cache["azimuth"]

    def beam_directions(self) -> np.ndarray:
        """Unit direction of every beam axis: (C, L, 3) float32, sensor frame. Cached."""
        if "directions" not in self._cache:
            az = self.column_azimuths_rad()[:, None] + self.azimuth_offsets_rad[None, :]
            el = np.broadcast_to(self.elevations_rad[None, :], az.shape)
            d = np.stack([exact.cos(el) * exact.cos(az), exact.cos(el) * exact.sin(az), exact.sin(el)], axis=-1)
            self._cache["directions"] = _readonly(d.astype(np.float32))
        return self._cache["directions"]

    def subray_directions(self) -> np.ndarray:
        """Unit direction of every sub-ray: (C, L * subrays, 3) float32, sensor frame. Cached.

        Sub-ray ``j`` of laser ``l`` is entry ``l * subrays + j``; ``j = 0`` is the beam axis,
        the others fill a cone of full angle ``beam_divergence_rad`` in a sunflower pattern.
        """
        k = self.subrays
        if k == 1:
            return self.beam_directions()
        if "subrays" not in self._cache:
            az = self.column_azimuths_rad()[:, None] + self.azimuth_offsets_rad[None, :]
            el = np.broadcast_to(self.elevations_rad[None, :], az.shape)
            d = np.stack([exact.cos(el) * exact.cos(az), exact.cos(el) * exact.sin(az), exact.sin(el)], axis=-1)
            e_az = np.stack([-exact.sin(az), exact.cos(az), np.zeros_like(az)], axis=-1)
            e_el = np.stack([-exact.sin(el) * exact.cos(az), -exact.sin(el) * exact.sin(az), exact.cos(el)], axis=-1)
            j = np.arange(k)
            rho = 0.5 * self.beam_divergence_rad * np.sqrt(j / (k - 1))
            phi = j * _GOLDEN_ANGLE
            dx, dy = rho * exact.cos(phi), rho * exact.sin(phi)
            sub = d[:, :, None, :] + dx[:, None] * e_az[:, :, None, :] + dy[:, None] * e_el[:, :, None, :]
            sub /= np.linalg.norm(sub, axis=-1, keepdims=True)
            c, n = self.columns_per_turn, self.n_lasers
            self._cache["subrays"] = _readonly(sub.reshape(c, n * k, 3).astype(np.float32))
        return self._cache["subrays"]

    # ---- construction --------------------------------------------------------------

    def replace(self, **changes) -> "LidarModel":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def preset(cls, name: str, **overrides) -> "LidarModel":
        """A named sensor (one of :data:`LIDAR_PRESETS`), with optional field overrides."""
        try:
            make = _PRESETS[name]
        except KeyError:
            raise ValueError(f"unknown LIDAR preset {name!r}; known: {', '.join(LIDAR_PRESETS)}") from None
        model = make()
        return model.replace(**overrides) if overrides else model

    def to_dict(self) -> dict:
        """JSON-ready description (arrays as lists), the inverse of :meth:`from_dict`."""
        out = {}
        for f in dataclasses.fields(self):
            if f.name.startswith("_"):
                continue
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "LidarModel":
        """A model from :meth:`to_dict` output; raises ``ValueError`` naming unknown fields."""
        known = {f.name for f in dataclasses.fields(cls) if not f.name.startswith("_")}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"LidarModel.from_dict: unknown field(s) {sorted(unknown)}")
        return cls(**d)


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.flags.writeable = False
    return a


def _hdl64e() -> LidarModel:
    # KITTI's Velodyne HDL-64E S2: upper block of 32 lasers from +2.0 to -8.33 deg (1/3 deg
    # apart), lower block of 32 from -8.83 to -24.8 deg (about 1/2 deg apart).
    elev = np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.8, 32)])
    return LidarModel(
        name="hdl64e",
        elevations_rad=np.deg2rad(elev),
        columns_per_turn=2048,
        rotation_hz=10.0,
        min_range_m=0.9,
        max_range_m=120.0,
        range_noise_m=0.02,
        range_noise_per_m=1e-4,
        range_noise_incidence_m=0.005,
        dropout_prob=0.0,
        dropout_range_coef=0.1,
        dropout_incidence_coef=0.15,
        beam_divergence_rad=2.0e-3,
        mount_height_m=1.73,
    )


def _vlp16() -> LidarModel:
    return LidarModel(
        name="vlp16",
        elevations_rad=np.deg2rad(np.arange(15.0, -15.1, -2.0)),
        columns_per_turn=1800,
        rotation_hz=10.0,
        min_range_m=0.5,
        max_range_m=100.0,
        range_noise_m=0.015,
        range_noise_per_m=1e-4,
        range_noise_incidence_m=0.005,
        dropout_range_coef=0.15,
        dropout_incidence_coef=0.15,
        beam_divergence_rad=3.0e-3,
        mount_height_m=1.8,
    )


def _os1_128() -> LidarModel:
    # Ouster OS1-128: 128 beams evenly over 45 deg; beams sit in four staggered columns of
    # the receiver, giving the repeating per-beam azimuth offsets below.
    offsets = np.tile(np.deg2rad([3.164, 1.055, -1.055, -3.164]), 32)
    return LidarModel(
        name="os1-128",
        elevations_rad=np.deg2rad(np.linspace(22.5, -22.5, 128)),
        azimuth_offsets_rad=offsets,
        columns_per_turn=1024,
        rotation_hz=10.0,
        min_range_m=0.3,
        max_range_m=120.0,
        range_noise_m=0.015,
        range_noise_per_m=1e-4,
        range_noise_incidence_m=0.005,
        dropout_range_coef=0.1,
        dropout_incidence_coef=0.15,
        beam_divergence_rad=3.1e-3,
        mount_height_m=1.8,
    )


def _paper_matlab() -> LidarModel:
    # The MATLAB LIDAR simulator of the paper's Experiment I: -30..+10 deg at 0.4 deg,
    # 0.2 deg azimuth steps, 100 m range, 1 cm range noise, mounted 1.72 m up. It casts every
    # ray from one pose at one instant (no rotating sweep): a global shutter.
    return LidarModel(
        name="paper-matlab",
        elevations_rad=np.deg2rad(np.linspace(10.0, -30.0, 101)),
        columns_per_turn=1800,
        rotation_hz=10.0,
        min_range_m=0.1,
        max_range_m=100.0,
        range_noise_m=0.01,
        mount_height_m=1.72,
        global_shutter=True,
    )


_PRESETS = {"hdl64e": _hdl64e, "vlp16": _vlp16, "os1-128": _os1_128, "paper-matlab": _paper_matlab}
