"""The street-aligned frame scar computes a link pair's maps in (issue 10: layouts whose streets do not run
along the world axes).

Why: ScaR's maps are the cells of an axis-aligned box, and every street it was trained on runs along x or y
(the generated worlds; training turns the maps only by flips and quarter turns). The same crossroad turned
by 37 degrees gave 0.8 scatterers a link against 8.5 (a channel review, 31st session), and a real log's map
frame (ENU, UTM) has its streets at any angle. So scar estimates, per pair of vehicles, the streets' direction from the
facades their two LiDARs see and computes the pair's maps in the world turned by that yaw (``msgs.frames``:
frame ``world_yaw/<deg>``), where the streets run along the grid as in training. Per pair, from its own clouds:
the streets near a link are the ones that matter, and a sharded graph (each scar worker seeing other vehicles)
computes the same maps as one worker. The channel model gets the whole map in that frame, and
the channel does not depend on the frame.

The estimate (the "Manhattan" assumption: facades in two perpendicular directions): the points above the cars
(z >= ``Z_MIN_M``) are projected on the two axes of the frame turned by theta, binned, and theta scores the
sum of the squared bin counts over both axes (facades along the axes pile their points into few bins). Coarse
over [-45, 45) degrees (a quarter turn is a symmetry of the trained model), then fine around the best.

The frame is held, not re-estimated freely: ``StreetFrame`` starts in the world frame and moves only when
another yaw scores clearly higher than the one it holds (``SWITCH_GAIN``), on a scene with a clear direction
(``MIN_PEAK_RATIO``). So on the generated, axis-aligned worlds it stays at exactly 0 (the maps are the ones
the model was trained and scored on, bit for bit), and a link's grid does not jitter from frame to frame (the
channel's time-consistent state lives in it; channel starts a link afresh when its frame changes).
The scores are integer bin counts, the same in numpy and numba.
"""
from __future__ import annotations

import math
import threading

import numpy as np

Z_MIN_M = 2.5            # points above the cars and most trucks' bodies: facades, poles, crowns
MAX_POINTS = 3000        # evenly strided subset of them (the estimate needs hundreds)
MIN_POINTS = 200         # fewer: no estimate (an open road, a sensor seeing only the ground)
COARSE_POINTS = 1000     # about this many of them in the coarse pass
COARSE_STEP_DEG, COARSE_BIN_M = 1.0, 0.5
FINE_HALF_DEG, FINE_STEP_DEG, FINE_BIN_M = 1.0, 0.05, 0.25
MIN_PEAK_RATIO = 2.0     # best coarse score over their median: a scene with one clear pair of directions
# the new yaw must score this much over the held one (fine bins), or the frame stays. Set on the held-out
# validation scenes, per pair (benchmarks/street_frame_gains.py, docs/scar/turned/street_frame_gains_val.txt; 810
# pairs a VTD): on the axis-aligned worlds the best yaw scores at most 1.72x the world frame (95th percentile
# 1.26x), turned by 5 degrees at least 3.58x, by 37 at least 5.49x
SWITCH_GAIN = 2.5
MIN_SWITCH_DEG = 0.5     # ... and differ from it by this much (a smaller turn moves a 60 m facade by < 0.5 m)
MAX_TURN_M = 7000.0      # a pair with a sensor farther from the origin in x or y keeps the world frame: turned, its
                         # coordinates grow by up to sqrt(2), past the maps' 10 km limit (input_guard)
EVERY_FRAMES = 50        # re-estimated every this many frames (5 s at 10 Hz: a new district, not a new lane), and
                         # after the first


def _scores_py(x, y, cos, sin, bin_m, out):
    """out[k] = sum over both axes of the squared bin counts of the points turned by -theta_k, / n^2; per axis the
    larger of two bin grids half a bin apart (a thin facade on a bin edge splits its points in two: one grid
    alone made the score of a yaw swing by up to 2x with where the edges fell)."""
    n = x.shape[0]
    for k in range(cos.shape[0]):
        c, s = cos[k], sin[k]
        t = 0
        for w in (x * c + y * s, y * c - x * s):
            q = (w - w.min()) / bin_m
            h0 = np.bincount(q.astype(np.int64))
            h1 = np.bincount((q + 0.5).astype(np.int64))
            t += max(int(h0 @ h0), int(h1 @ h1))
        out[k] = float(t) / (float(n) * float(n))


def _scores_nb(x, y, cos, sin, bin_m, out):  # pragma: no cover - compiled twin of _scores_py
    n = x.shape[0]
    u = np.empty(n)
    v = np.empty(n)
    for k in range(cos.shape[0]):
        c, s = cos[k], sin[k]
        umin, vmin = np.inf, np.inf
        umax, vmax = -np.inf, -np.inf
        for i in range(n):
            u[i] = x[i] * c + y[i] * s
            v[i] = y[i] * c - x[i] * s
            umin, umax = min(umin, u[i]), max(umax, u[i])
            vmin, vmax = min(vmin, v[i]), max(vmax, v[i])
        t = 0
        for w, lo, hi in ((u, umin, umax), (v, vmin, vmax)):
            h0 = np.zeros(int((hi - lo) / bin_m) + 2, np.int64)
            h1 = np.zeros(int((hi - lo) / bin_m) + 2, np.int64)
            for i in range(n):
                q = (w[i] - lo) / bin_m
                h0[int(q)] += 1
                h1[int(q + 0.5)] += 1
            t0, t1 = 0, 0
            for j in range(h0.shape[0]):
                t0 += h0[j] * h0[j]
                t1 += h1[j] * h1[j]
            t += max(t0, t1)
        out[k] = float(t) / (float(n) * float(n))


_scores = _scores_py
AVAILABLE = False
_LOCK = threading.Lock()


def warm_up(background: bool = False, after=None) -> bool:
    """Compile (or load from numba's cache) the scores, then use them; False without numba (numpy's are the same
    numbers, ~3x slower). As the other kernels (somv2v/jit.py): ``after`` runs first, so no two threads import
    numba at once."""
    from somv2v.jit import compile_once
    return compile_once(_LOCK, lambda: AVAILABLE, _build, "street-frame-warm-up", background, after)


def _build(jit) -> None:
    global _scores, AVAILABLE
    f = jit(_scores_nb)
    xs = np.array([0.0, 1.0])
    f(xs, xs, np.ones(1), np.zeros(1), 0.5, np.empty(1))
    _scores = f
    AVAILABLE = True


def scores(x, y, thetas_deg, bin_m: float) -> np.ndarray:
    """Each yaw's score on the points (x, y) (float64 arrays)."""
    th = np.radians(np.asarray(thetas_deg, np.float64))
    out = np.empty(len(th))
    _scores(x, y, np.cos(th), np.sin(th), float(bin_m), out)
    return out


def tall_points(clouds, z_min: float = Z_MIN_M, max_points: int = MAX_POINTS):
    """x, y of the clouds' points at z >= z_min, evenly strided to at most max_points (clouds: objects with
    x, y, z columns, e.g. VehicleCloud), relative to their first point (the frame's extent, not the distance
    from the origin, sets the bins)."""
    xs = [np.asarray(c.x)[np.asarray(c.z) >= z_min] for c in clouds]
    ys = [np.asarray(c.y)[np.asarray(c.z) >= z_min] for c in clouds]
    x = np.concatenate(xs) if xs else np.zeros(0)
    y = np.concatenate(ys) if ys else np.zeros(0)
    step = max(1, -(-len(x) // max_points))
    x, y = np.ascontiguousarray(x[::step], np.float64), np.ascontiguousarray(y[::step], np.float64)
    if len(x):
        x, y = x - x[0], y - y[0]
    return x, y


def _wrap(deg: float) -> float:
    """deg in [-45, 45): a quarter turn is a symmetry of the trained model (flips and transposes in training)."""
    return (deg + 45.0) % 90.0 - 45.0


def estimate(x, y, held_deg: float = 0.0):
    """(yaw_deg, gain, peak_ratio) of the streets' direction in the points' frame: the yaw in [-45, 45) whose turn
    brings the facades onto the axes, its fine score over the score of ``held_deg`` (the frame held now), and the
    coarse peak over the coarse median. None with fewer than MIN_POINTS points."""
    if len(x) < MIN_POINTS:
        return None
    coarse = np.arange(-45.0, 45.0, COARSE_STEP_DEG)
    k = max(1, len(x) // COARSE_POINTS)   # the coarse pass on a third of them: it only has to find the peak
    sc = scores(np.ascontiguousarray(x[::k]), np.ascontiguousarray(y[::k]), coarse, COARSE_BIN_M)
    best = float(coarse[int(np.argmax(sc))])
    ratio = float(sc.max() / max(np.median(sc), 1e-12))
    fine = best + np.arange(-FINE_HALF_DEG, FINE_HALF_DEG + FINE_STEP_DEG / 2, FINE_STEP_DEG)
    fine = np.append(fine, held_deg)   # the held frame's own score, on the same bins
    sf = scores(x, y, fine, FINE_BIN_M)
    j = int(np.argmax(sf[:-1]))
    return _wrap(float(fine[j])), float(sf[j] / max(sf[-1], 1e-12)), ratio


def parse_align(value) -> str | float:
    """scar's ``align`` parameter: "streets" (estimated, the default), "off" (the world frame), or a fixed yaw in
    degrees (the streets' direction known from a map). Raises ValueError with the reason."""
    if isinstance(value, bool):   # YAML 1.1 reads off / on (a launch file's align: off) as booleans
        return "streets" if value else "off"
    if value in ("streets", "off"):
        return value
    if isinstance(value, (int, float)) and math.isfinite(value) and abs(value) <= 360:
        return float(value)
    raise ValueError(f"align {value!r}: should be streets, off or a yaw in degrees (within +-360)")


class StreetFrame:
    """The yaw of the frame one pair's maps are computed in, held across frames (see the module docstring).

    ``yaw_deg`` is rounded to the 0.001 degree that ``msgs.frames.rotated_frame_id`` writes, and all
    arithmetic uses that rounded value, so a reader of the frame id turns by exactly the same angle.
    ``phase`` staggers the re-estimates of a node's pairs over the EVERY_FRAMES frames."""

    def __init__(self, align="streets", every: int = EVERY_FRAMES, phase: int = 0):
        self.mode = parse_align(align)
        self.every, self.phase = max(1, int(every)), int(phase)
        self.reset()

    def reset(self) -> None:
        self.yaw_deg = round(_wrap(self.mode), 3) if isinstance(self.mode, float) else 0.0
        self.frames = 0
        self.changes = 0

    @property
    def frame_id(self) -> str:
        from msgs.frames import rotated_frame_id
        return rotated_frame_id(self.yaw_deg)

    def due(self) -> bool:
        """Whether this frame re-estimates (counts the frame): the first, then one in ``every``."""
        k = self.frames
        self.frames += 1
        return self.mode == "streets" and (k == 0 or (k + self.phase) % self.every == 0)

    def update(self, clouds) -> bool:
        """Re-estimate on world-frame clouds (objects with x, y, z columns); True when the frame moved."""
        est = estimate(*tall_points(clouds), self.yaw_deg)
        if est is None:
            return False
        yaw, gain, ratio = est
        if ratio < MIN_PEAK_RATIO or gain < SWITCH_GAIN or abs(_wrap(yaw - self.yaw_deg)) < MIN_SWITCH_DEG:
            return False
        new = round(yaw, 3)
        if new == self.yaw_deg:
            return False
        self.yaw_deg = new
        self.changes += 1
        return True

    def cloud(self, vc):
        """A world-frame VehicleCloud in this frame (itself in the world frame): x, y turned by -yaw, z kept."""
        if self.yaw_deg == 0.0:
            return vc
        from msgs.frames import turn_xy
        from somv2v.scar.features import VehicleCloud
        return VehicleCloud(columns=(*turn_xy(vc.x, vc.y, -self.yaw_deg), vc.z))

    def _into(self, a) -> np.ndarray:
        """A copy of the world array ``a`` (x, y first) with x, y turned into this frame."""
        from msgs.frames import turn_xy
        out = np.array(a, np.float64)
        out[0], out[1] = turn_xy(out[0], out[1], -self.yaw_deg)
        return out

    def pose(self, pose) -> np.ndarray:
        """A world pose [x, y, z, yaw] in this frame (the array itself in the world frame)."""
        if self.yaw_deg == 0.0:
            return pose
        p = self._into(pose)
        p[3] = p[3] - math.radians(self.yaw_deg)
        return p

    def vector(self, v) -> np.ndarray:
        """A world vector [x, y, z] (a velocity) in this frame."""
        return v if self.yaw_deg == 0.0 else self._into(v)
