"""The immutable ``Track``: a closed reference line sampled uniformly in arc length, with Frenet tools.

Frames: world x east, y north, heading CCW from +x [rad]; lateral offsets ``d`` / ``e_y`` [m] positive to
the left of the driving direction; stations ``s`` [m] in ``[0, length)``; robot frame x forward, y left.

Between samples the reference is modelled by the osculating circle of the nearest sample ``j``
(position ``z_j + T_j (u + i kappa_j u^2 / 2)``, heading ``psi_j + kappa_j u``, ``|u| <= ds/2``); ``pose_at``
and ``project`` use the same model, so a round trip is exact to well below a millimetre, and on a
circle of radius 17 m sampled every 0.1 m the model is within 1e-7 m of the true arc.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lanenav_gym.errors import TrackError
from lanenav_gym.track.kernels import (
    LOOKAHEAD_STRIDE,
    kernel_matrix,
    lookahead_batch,
    lookahead_steps,
    pose_batch,
    project_batch,
)
from lanenav_gym.track.markings import LineMarking, Markings, span_length

__all__ = ["Track", "check_drivable"]

_PAD_M = 25.0          # periodic padding of the lookup tables [m] (local windows and lookahead spans)


def _readonly(a: NDArray[Any]) -> NDArray[Any]:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def _per_sample(name: str, value: ArrayLike, m: int, *, positive: bool) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(m, float(arr))
    if arr.shape != (m,):
        raise TrackError(f"Track.{name} must be a scalar or shape ({m},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise TrackError(f"Track.{name} must be finite")
    if positive and not np.all(arr > 0):
        raise TrackError(f"Track.{name} must be > 0 everywhere, min is {arr.min()}")
    return arr.copy()


def _check_offsets_fold(name: str, kp: NDArray[np.float64], markings: Markings, lane_width: float,
                        ds: float) -> None:
    """TrackError if a corner is tighter than the offset of a lane line on its inner side (the offset
    curve at ``d`` folds where ``kappa * d >= 1``): the lane lines could not be painted or followed."""
    offs = [ln.offset_m for ln in markings.lines] or [0.5 * lane_width, -0.5 * lane_width]
    left = max([d for d in offs if d > 0], default=0.0)
    right = -min([d for d in offs if d < 0], default=0.0)
    for side, d, k in (("left", left, kp), ("right", right, -kp)):
        if d <= 0:
            continue
        i = int(np.argmax(k))
        if k[i] * d >= 1.0:
            raise TrackError(
                f"Track {name!r}: the corner at s = {i * ds:.1f} m has radius {1.0 / k[i]:.2f} m, tighter "
                f"than its inner ({side}) lane line at {d:.2f} m from the reference (the lane folds); "
                f"allowed: corner radius > {d:.2f} m (smooth the corner or lower lane_width)")


def check_drivable(track: Track, v_min: float, omega_max: float) -> None:
    """TrackError if the tightest corner of ``track`` is tighter than the robot's turning radius at its
    lowest speed, ``v_min / omega_max`` [m] (it could not follow the lane at any allowed action)."""
    kmax = float(np.abs(track.curvature).max())
    if omega_max <= 0 or kmax <= 0:
        return
    r_turn = v_min / omega_max
    if kmax * r_turn > 1.0:
        i = int(np.argmax(np.abs(track.curvature)))
        raise TrackError(
            f"track {track.name!r}: the corner at s = {i * track.ds:.1f} m has radius {1.0 / kmax:.2f} m, "
            f"tighter than the robot's turning radius v_min / omega_max = {v_min:g} / {omega_max:g} = "
            f"{r_turn:.2f} m; allowed: corner radius >= {r_turn:.2f} m (lower v_min or raise omega_max)")


class Track:
    """An immutable closed track (see module docstring for frames and the interpolation model).

    Attributes:
        name: canonical name ("ai-formula", "suzuka", "random:3", a file stem, ...).
        length: closed reference length [m]; ds: sample spacing [m] (= length / M).
        s (M,) [m], xy (M,2) [m], heading (M,) [rad, unwrapped], curvature (M,) [1/m, left positive].
        lane_width: driving-lane width [m], line centre to line centre.
        road_left, road_right (M,) [m] > 0: distance from the reference to the left / right road edge.
        markings: painted lines, zebras and stop lines.
        boundaries: (left, right) world xy polylines of the real track edges (TUM) or None.
        start_s: start station [m]. source: where the geometry came from.
    """

    name: str
    length: float
    ds: float
    s: NDArray[np.float64]
    xy: NDArray[np.float64]
    heading: NDArray[np.float64]
    curvature: NDArray[np.float64]
    lane_width: float
    road_left: NDArray[np.float64]
    road_right: NDArray[np.float64]
    markings: Markings
    boundaries: tuple[NDArray[np.float64], NDArray[np.float64]] | None
    start_s: float
    source: str

    def __init__(self, name: str, xy: ArrayLike, heading: ArrayLike, curvature: ArrayLike, *,
                 length: float | None = None, lane_width: float = 3.5,
                 road_left: ArrayLike = 3.0, road_right: ArrayLike = 3.0,
                 markings: Markings | None = None,
                 boundaries: tuple[ArrayLike, ArrayLike] | None = None,
                 start_s: float = 0.0, source: str = "") -> None:
        """Build from uniform samples of a closed reference line (sample M-1 is followed by sample 0).

        Args:
            xy: (M,2) [m] samples, equally spaced in arc length, first point not repeated, M >= 4.
            heading: (M,) [rad] tangent heading; curvature: (M,) [1/m].
            length: closed length [m]; default the closed polyline length.
            road_left, road_right: scalar or (M,) distances [m] to the road edges, > 0.
        Raises:
            TrackError for malformed arrays (shape, non-finite, non-uniform spacing, ...).
        """
        xy_a = np.array(xy, dtype=np.float64)
        if xy_a.ndim != 2 or xy_a.shape[1] != 2 or xy_a.shape[0] < 4:
            raise TrackError(f"Track {name!r}: xy must have shape (M, 2) with M >= 4, got {xy_a.shape}")
        m = xy_a.shape[0]
        if not np.all(np.isfinite(xy_a)):
            raise TrackError(f"Track {name!r}: xy contains NaN or inf")
        hd = np.unwrap(_per_sample("heading", heading, m, positive=False))
        kp = _per_sample("curvature", curvature, m, positive=False)
        seg = np.hypot(*(np.roll(xy_a, -1, axis=0) - xy_a).T)
        if length is None:
            length = float(seg.sum())
        length = float(length)
        if not (math.isfinite(length) and length > 0):
            raise TrackError(f"Track {name!r}: length must be finite and > 0, got {length}")
        ds = length / m
        if seg.min() < 0.5 * ds or seg.max() > 1.5 * ds:
            raise TrackError(f"Track {name!r}: samples are not uniformly spaced (segment lengths "
                             f"{seg.min():.4g}..{seg.max():.4g} m for ds = {ds:.4g} m)")
        if not (isinstance(lane_width, (int, float)) and math.isfinite(lane_width) and lane_width > 0):
            raise TrackError(f"Track {name!r}: lane_width must be finite and > 0, got {lane_width!r}")
        rl = _per_sample("road_left", road_left, m, positive=True)
        rr = _per_sample("road_right", road_right, m, positive=True)
        if markings is None:
            markings = Markings()
        if not isinstance(markings, Markings):
            raise TrackError(f"Track {name!r}: markings must be a Markings, got {type(markings).__name__}")
        markings.validate_for(length)
        _check_offsets_fold(name, kp, markings, float(lane_width), ds)
        bnd: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        if boundaries is not None:
            left, right = (np.array(b, dtype=np.float64) for b in boundaries)
            for side, b in (("left", left), ("right", right)):
                if b.ndim != 2 or b.shape[1] != 2 or not np.all(np.isfinite(b)):
                    raise TrackError(f"Track {name!r}: {side} boundary must be a finite (K, 2) array")
            bnd = (_readonly(left), _readonly(right))
        start_s = float(start_s)
        if not 0.0 <= start_s < length:
            raise TrackError(f"Track {name!r}: start_s must be in [0, {length}), got {start_s}")

        d = self.__dict__
        d["name"] = str(name)
        d["length"] = length
        d["ds"] = ds
        d["s"] = _readonly(np.arange(m) * ds)
        d["xy"] = _readonly(xy_a)
        d["heading"] = _readonly(hd)
        d["curvature"] = _readonly(kp)
        d["lane_width"] = float(lane_width)
        d["road_left"] = _readonly(rl)
        d["road_right"] = _readonly(rr)
        d["markings"] = markings
        d["boundaries"] = bnd
        d["start_s"] = start_s
        d["source"] = str(source)
        self._precompute()

    # ------------------------------------------------------------------ internals
    def _precompute(self) -> None:
        d = self.__dict__
        m = len(self.s)
        pad = int(math.ceil(_PAD_M / self.ds)) + 2
        idx = np.arange(-pad, m + pad)
        z = self.xy[:, 0] + 1j * self.xy[:, 1]
        tc = np.exp(-1j * self.heading)           # conj of the unit tangent: multiplying rotates into it
        ztab = np.empty((m + 2 * pad, 2), dtype=np.complex128)
        ztab[:, 0] = np.take(z, idx, mode="wrap")
        ztab[:, 1] = np.take(tc, idx, mode="wrap")
        rtab = np.empty((m + 2 * pad, 3), dtype=np.float64)
        rtab[:, 0] = np.take(self.curvature, idx, mode="wrap")
        rtab[:, 1] = np.take(self.heading, idx, mode="wrap")
        rtab[:, 2] = idx * self.ds                # unwrapped station of each padded sample
        d["_m"] = m
        d["_pad"] = pad
        d["_inv_ds"] = 1.0 / self.ds
        d["_z"] = _readonly(z)
        d["_ztab"] = _readonly(ztab)
        d["_rtab"] = _readonly(rtab)
        d["_la_cache"] = {}
        d["_kdtree"] = None

    def __setattr__(self, key: str, value: object) -> None:
        raise AttributeError(f"Track is immutable (cannot set {key!r})")

    def __delattr__(self, key: str) -> None:
        raise AttributeError(f"Track is immutable (cannot delete {key!r})")

    def __getstate__(self) -> dict[str, object]:
        keep = ("name", "length", "ds", "s", "xy", "heading", "curvature", "lane_width", "road_left",
                "road_right", "markings", "boundaries", "start_s", "source")
        return {k: self.__dict__[k] for k in keep}

    def __setstate__(self, state: dict[str, object]) -> None:
        for k, v in state.items():
            if isinstance(v, np.ndarray):
                v = _readonly(v.copy())
            elif k == "boundaries" and v is not None:
                v = tuple(_readonly(np.array(b)) for b in v)  # type: ignore[union-attr]
            self.__dict__[k] = v
        self._precompute()

    def __repr__(self) -> str:
        return (f"Track(name={self.name!r}, length={self.length:.3f} m, ds={self.ds:.4f} m, "
                f"M={self._m}, lane_width={self.lane_width} m)")

    def _nearest_global(self, q: NDArray[np.complex128]) -> NDArray[np.intp]:
        tree = self._kdtree
        if tree is None:
            from scipy.spatial import cKDTree

            tree = cKDTree(self.xy)
            self.__dict__["_kdtree"] = tree
        _, j = tree.query(np.column_stack([q.real, q.imag]))
        return np.asarray(j, dtype=np.intp) + self._pad

    # ------------------------------------------------------------------ public API
    def pose_at(self, s: ArrayLike, offset: ArrayLike = 0.0
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """World pose of the point at station ``s`` [m] (wrapped modulo length), ``offset`` [m] to the left.

        Returns (x, y, heading) arrays broadcast over s and offset; heading [rad] is the reference's
        (unwrapped within one lap) tangent heading at s. Compiled: ``lanenav_gym.track.kernels.point_at``.
        """
        s_a, off = np.broadcast_arrays(np.asarray(s, dtype=np.float64), np.asarray(offset, dtype=np.float64))
        shape = s_a.shape
        x, y, h = np.empty(s_a.size), np.empty(s_a.size), np.empty(s_a.size)
        pose_batch(np.ascontiguousarray(s_a).ravel(), np.ascontiguousarray(off).ravel(), kernel_matrix(self),
                   self.ds, self.length, x, y, h)
        return x.reshape(shape), y.reshape(shape), h.reshape(shape)

    def curvature_at(self, s: ArrayLike) -> NDArray[np.float64]:
        """Curvature [1/m] at station(s) ``s`` (linear between samples, s wrapped)."""
        u = np.remainder(np.asarray(s, dtype=np.float64), self.length) * self._inv_ds
        i = np.floor(u)
        t = u - i
        g = i.astype(np.intp) + self._pad
        kp = self._rtab[:, 0]
        return kp[g] * (1.0 - t) + kp[g + 1] * t

    def sample(self, ds: float, offset: float = 0.0
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Resample every ~``ds`` m (exactly ``length / round(length/ds)``): (s, x, y, heading).

        With an offset the points lie on the offset line but ``s`` stays the reference station.
        """
        if not (math.isfinite(ds) and ds > 0):
            raise TrackError(f"sample: ds must be finite and > 0, got {ds!r}")
        n = max(4, int(round(self.length / ds)))
        s = np.arange(n) * (self.length / n)
        x, y, h = self.pose_at(s, offset)
        return s, x, y, h

    def polyline(self, offset: ArrayLike = 0.0, closed: bool = False) -> NDArray[np.float64]:
        """(M,2) world xy [m] of the line ``offset`` [m] (scalar or (M,)) left of the reference at every sample.

        The polyline is implicitly closed; ``closed=True`` repeats the first point at the end (M+1 rows).
        """
        off = np.asarray(offset, dtype=np.float64)
        z = self._z + off * 1j * np.conj(self._ztab[self._pad:self._pad + self._m, 1])
        out = np.column_stack([z.real, z.imag])
        return np.vstack([out, out[:1]]) if closed else out

    def line_arclength(self, offset: float) -> NDArray[np.float64]:
        """Cumulative arc length [m] of the line ``offset`` at every sample (M+1 values, closed lap)."""
        p = self.polyline(offset, closed=True)
        return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])

    def line_pieces(self, line: LineMarking) -> NDArray[np.float64]:
        """Painted pieces of a LineMarking as reference-station intervals ``(P,2)`` [m].

        Each row is ``(s_a, s_b)`` with ``0 <= s_a < length`` and ``s_b > s_a`` (``s_b`` may exceed length:
        the piece wraps through s = 0). Dash lengths are measured along the line's own arc length.
        """
        span = span_length(line.s_start, line.s_end, self.length)
        if line.pattern == "solid":
            return np.array([[line.s_start % self.length, line.s_start % self.length + span]])
        sig1 = self.line_arclength(line.offset_m)
        lap = sig1[-1]
        s_tab = np.concatenate([np.arange(self._m) * self.ds, self.length + np.arange(self._m + 1) * self.ds])
        sig_tab = np.concatenate([sig1[:-1], lap + sig1])
        s0 = line.s_start % self.length
        sig0 = float(np.interp(s0, s_tab, sig_tab))
        lam = float(np.interp(s0 + span, s_tab, sig_tab)) - sig0
        p = line.period_m
        k0 = math.floor((0.0 - line.phase_m) / p) - 1
        k1 = math.ceil((lam - line.phase_m) / p) + 1
        starts = line.phase_m + p * np.arange(k0, k1 + 1)
        a = np.clip(starts, 0.0, lam)
        b = np.clip(starts + line.on_m, 0.0, lam)
        keep = b - a > 1e-9
        a, b = a[keep], b[keep]
        sa = np.interp(sig0 + a, sig_tab, s_tab)
        sb = np.interp(sig0 + b, sig_tab, s_tab)
        shift = np.floor(sa / self.length) * self.length
        return np.column_stack([sa - shift, sb - shift])

    def project(self, xy: ArrayLike, s_guess: ArrayLike | None = None, window_m: float = 5.0
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Frenet projection of world points onto the reference line.

        Args:
            xy: (N,2) [m] world points ((2,) is treated as N = 1).
            s_guess: (N,) [m] stations to search from: the nearest sample is found by a local descent over
                at most +-window_m, so the local branch is kept where the track crosses itself (Suzuka);
                None = global nearest sample (KD-tree; the wrong branch is possible at a crossing).
        Returns:
            (s, e_y, heading_ref), each (N,): station [m] in [0, length), signed lateral offset [m] (left +),
            reference heading [rad] at s (the unwrapped sample heading, within one lap of ``heading[0]``).

        The nearest sample is refined onto its osculating circle (sub-millimetre); the computation is the
        compiled ``lanenav_gym.track.kernels.project_row``, row by row.
        """
        p = np.asarray(xy, dtype=np.float64)
        if p.ndim == 1:
            p = p[None, :]
        if p.ndim != 2 or p.shape[1] != 2:
            raise TrackError(f"project: xy must have shape (N, 2), got {np.shape(xy)}")
        n = p.shape[0]
        if s_guess is None:
            sg = self._nearest_global(p[:, 0] + 1j * p[:, 1]).astype(np.float64)
            sg = (sg - self._pad) * self.ds
            window = 2
        else:
            sg = np.asarray(s_guess, dtype=np.float64)
            if sg.shape != (n,):
                try:
                    sg = np.broadcast_to(sg, (n,))
                except ValueError:
                    raise TrackError(f"project: s_guess of shape {np.shape(s_guess)} does not match {n} "
                                     "points") from None
            window = max(1, int(window_m * self._inv_ds + 0.5))
        out_s, out_e, out_h = np.empty(n), np.empty(n), np.empty(n)
        project_batch(p, sg, kernel_matrix(self), self.ds, self.length, window, out_s, out_e, out_h)
        return out_s, out_e, out_h

    def lookahead_points(self, pose: ArrayLike, s: ArrayLike, distances: Sequence[float] = (2.0, 2.5, 3.0)
                         ) -> NDArray[np.float64]:
        """Robot-frame points [m] where the reference line crosses ``x_robot = d`` for each distance d.

        Args:
            pose: (N,3) world poses (x [m], y [m], phi [rad]); s: (N,) their stations [m].
            distances: K > 0 increasing lookahead distances [m].
        Returns:
            (N,K,2) robot-frame (x forward, y left) points: the first crossing of the reference line searched
            forward from s over ``2*max(d) + 2`` m (samples every 0.1 m, linear interpolation between the
            bracketing samples: error below ~0.1 mm for curve radii >= 10 m); where there is none, the
            reference point at arc length ``s + d``. Compiled: ``lanenav_gym.track.kernels.lookahead_row``.
        """
        pz = np.asarray(pose, dtype=np.float64)
        if pz.ndim == 1:
            pz = pz[None, :]
        dq = self._la_distances(distances)
        n = pz.shape[0]
        s_a = np.asarray(s, dtype=np.float64)
        if s_a.shape != (n,):
            s_a = np.broadcast_to(s_a, (n,))
        out = np.empty((n, len(dq), 2))
        lookahead_batch(pz, s_a, dq, kernel_matrix(self), self.ds, self.length, LOOKAHEAD_STRIDE,
                        lookahead_steps(self.ds, float(dq[-1])), out)
        return out

    def _la_distances(self, distances: Sequence[float]) -> NDArray[np.float64]:
        key = distances if type(distances) is tuple else tuple(np.asarray(distances, dtype=float).ravel())
        got = self._la_cache.get(key)
        if got is None:
            got = np.asarray(key, dtype=np.float64)
            if (got.ndim != 1 or len(got) == 0 or not np.all(np.isfinite(got)) or np.any(got <= 0)
                    or np.any(np.diff(got) < 0)):
                raise TrackError(f"lookahead distances must be finite, > 0 and increasing, got {distances!r}")
            self._la_cache[key] = got
        return got

