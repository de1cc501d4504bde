"""Parameters of the multi-modal channel model (paper Sec. IV-A, IV-B, V).

The fitted values live in ``somv2v/data/channel_params.json`` (written by ``somv2v channel fit``),
one block per VTD. ``ChannelParams()`` holds neutral defaults used until a fit exists; every
loaded block says whether it was fitted (``fitted``) and from what (``source``).
"""
from __future__ import annotations

import bisect
import json
import math
import numbers
import reprlib

import numpy as np
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from .errors import ChannelParamsError

PARAMS_PATH = Path(__file__).resolve().parent.parent / "data" / "channel_params.json"
VTDS = ("high", "medium", "low")


def interp(x: float, xp, fp) -> float:
    """np.interp(x, xp, fp) for one float, in plain floats: the same formula and result (a test
    compares them), ~1 us instead of ~35 us, once per link and frame (issue 13)."""
    if x <= xp[0]:
        return float(fp[0])
    if x >= xp[-1]:
        return float(fp[-1])
    j = bisect.bisect_right(xp, x) - 1
    if xp[j] == x:
        return float(fp[j])
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    return float(slope * (x - xp[j]) + fp[j])


@dataclass
class ChannelParams:
    # Path power P = exp(-chi*tau - nu) * 10^(-rho/10), rho ~ N(0, sigma_rho^2) dB  (Sec. IV-A)
    chi_s: float = 2.0e7          # 1/s, static
    nu_s: float = 0.0
    sigma_rho_s_db: float = 4.0
    chi_d: float = 2.0e7          # 1/s, dynamic
    nu_d: float = 0.0
    sigma_rho_d_db: float = 4.0
    # Ricean factor and power ratios of the non-LoS part (Theta_GR + Theta_s + Theta_d = 1)
    k_factor_db: float = 6.0
    theta_gr: float = 0.4
    theta_s: float = 0.4
    theta_d: float = 0.2
    # Time variation of K and Theta through the link distance D_tcv(t) (paper: Upsilon(t), Theta(t)):
    # tables at distance-bin centres, linearly interpolated; empty = the constants above.
    dist_table_m: list = field(default_factory=list)
    k_factor_db_table: list = field(default_factory=list)
    theta_table: list = field(default_factory=list)          # [[GR, s, d], ...]
    # Theta when the LiDAR sees the LoS blocked (the ground reflection is usually blocked too)
    theta_blocked: list = field(default_factory=list)        # [GR, s, d]; empty = the constants
    # Frequency-dependent factor (f/fc)^vartheta of the non-LoS components (Sec. IV-C)
    vartheta: float = 0.0
    # Mean of the exponential virtual-link delay tau' between twin clusters (s)
    tau_virtual_mean_s: float = 5.0e-9
    # Large-scale path gain of the whole CIR: G_dB = pl_intercept_db - 10*pl_exponent*log10(d/1 m)
    pl_intercept_db: float = -61.4   # free space at 28 GHz, 1 m
    pl_exponent: float = 2.0
    # ... and when the LiDAR sees the LoS blocked
    pl_nlos_intercept_db: float = -61.4
    pl_nlos_exponent: float = 3.0
    # Scatterer classification and clustering (Sec. IV-A, IV-B)
    h_th_m: float = 1.5
    dbscan_eps_cells: float = 1.0     # DBSCAN eps in units of the larger label-cell side
    dbscan_min_samples: int = 2
    unknown_as_static: bool = True    # unknown scatterers join the static component (see docs/channel.md)
    placement: str = "uniform"       # "uniform" in the label cell (paper) or "lidar": on its occupied feature cells
    los_blockage: bool = True         # drop the LoS path when the LiDAR maps show an obstacle on the Tx-Rx line
    fallback_scatterers: int = 4      # per class left empty by the map: LiDAR-surface scatterers carrying its share
    # Dynamic clusters: velocity when no LiDAR track exists yet (m/s, world frame)
    v_dyn_default: tuple = (0.0, 0.0, 0.0)
    v_track_max_mps: float = 40.0     # gate of the LiDAR blob tracker
    # Book-keeping
    fitted: bool = False
    source: str = "defaults"
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        self._coerce()
        self.v_dyn_default = tuple(float(v) for v in self.v_dyn_default)
        self.validate()

    def _coerce(self) -> None:
        """Each field to its declared kind, or ChannelParamsError naming it: a parameter file's "x", 10**400 or
        [1, "a"] otherwise surfaced as a numpy or overflow error at the first map (review, eighteenth session)."""
        def number(name, v):
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
                raise ChannelParamsError(f"channel parameter {name} = {reprlib.repr(v)} should be a number")
            try:
                x = float(v)
            except OverflowError:
                raise ChannelParamsError(f"channel parameter {name} = {reprlib.repr(v)} is out of range") from None
            if not math.isfinite(x):
                raise ChannelParamsError(f"channel parameter {name} is not finite ({v})")
            return x

        for f in fields(self):
            v = getattr(self, f.name)
            if f.type in ("float", float):
                setattr(self, f.name, number(f.name, v))
            elif f.type in ("int", int):
                if isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_, numbers.Integral)) \
                        and math.isfinite(v) and float(v).is_integer():
                    v = int(v)   # JSON's 2.0
                    setattr(self, f.name, v)
                if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral):
                    raise ChannelParamsError(f"channel parameter {f.name} = {reprlib.repr(v)} should be an integer")
            elif f.type in ("bool", bool):
                if not isinstance(v, (bool, np.bool_)):
                    raise ChannelParamsError(f"channel parameter {f.name} = {reprlib.repr(v)} should be true or false")
            elif f.type in ("str", str):
                if not isinstance(v, str):
                    raise ChannelParamsError(f"channel parameter {f.name} = {reprlib.repr(v)} should be a string")
            elif f.type in ("list", list, "tuple", tuple):
                if isinstance(v, np.ndarray):
                    v = v.tolist() if f.type in ("list", list) else tuple(v.tolist())
                if not isinstance(v, (list, tuple)):
                    raise ChannelParamsError(f"channel parameter {f.name} = {reprlib.repr(v)} should be a list")
                rows = [list(r) if isinstance(r, (list, tuple)) else r for r in v]
                setattr(self, f.name, type(v)(
                    [number(f.name, x) for x in r] if isinstance(r, list) else number(f.name, r) for r in rows))
            elif f.type in ("dict", dict) and not isinstance(v, dict):
                raise ChannelParamsError(f"channel parameter {f.name} = {reprlib.repr(v)} should be a map")
        d = self.dist_table_m
        if any(b <= a for a, b in zip(d, d[1:])):
            raise ChannelParamsError("dist_table_m must be strictly increasing")

    # ---- derived ---------------------------------------------------------------------------
    @property
    def k_factor(self) -> float:
        return 10.0 ** (self.k_factor_db / 10.0)

    def thetas(self, distance_m: float | None = None, blocked: bool = False) -> tuple[float, float, float]:
        """(Theta_GR, Theta_s, Theta_d) for a link state, renormalised to sum to exactly 1."""
        if blocked and len(self.theta_blocked) == 3:
            t = tuple(self.theta_blocked)
        elif distance_m is not None and self.theta_table and self.dist_table_m:
            d = self.dist_table_m
            th = self.theta_table
            if distance_m <= d[0]:
                t = tuple(th[0])
            elif distance_m >= d[-1]:
                t = tuple(th[-1])
            else:   # linear interpolation in plain floats (called once per link and frame)
                i = next(k for k in range(1, len(d)) if d[k] >= distance_m)
                w = (distance_m - d[i - 1]) / (d[i] - d[i - 1])
                t = tuple(th[i - 1][c] * (1 - w) + th[i][c] * w for c in range(3))
        else:
            t = (self.theta_gr, self.theta_s, self.theta_d)
        t = tuple(max(float(x), 0.0) for x in t)
        s = sum(t)
        if s <= 0:
            return (1 / 3, 1 / 3, 1 / 3)
        return (t[0] / s, t[1] / s, t[2] / s)

    def k_factor_at(self, distance_m: float | None = None) -> float:
        """Linear Ricean factor for a link of this length."""
        if distance_m is not None and self.k_factor_db_table and self.dist_table_m:
            return 10.0 ** (interp(float(distance_m), self.dist_table_m, self.k_factor_db_table) / 10.0)
        return self.k_factor

    def validate(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ChannelParamsError(f"channel parameter {f.name} is not finite ({v})")
        if min(self.theta_gr, self.theta_s, self.theta_d) < 0 or (self.theta_gr + self.theta_s + self.theta_d) <= 0:
            raise ChannelParamsError("power ratios theta_gr/theta_s/theta_d must be >= 0 with a positive sum")
        if self.chi_s < 0 or self.chi_d < 0:   # exp(-chi tau): a path's power cannot grow with its delay
            raise ChannelParamsError("chi_s and chi_d must be >= 0")
        if self.tau_virtual_mean_s < 0:
            raise ChannelParamsError("tau_virtual_mean_s must be >= 0")
        if self.sigma_rho_s_db < 0 or self.sigma_rho_d_db < 0:
            raise ChannelParamsError("sigma_rho must be >= 0")
        if self.dbscan_eps_cells <= 0 or self.dbscan_min_samples < 1:
            raise ChannelParamsError("dbscan_eps_cells must be > 0 and dbscan_min_samples >= 1")
        n = len(self.dist_table_m)
        if len(self.k_factor_db_table) not in (0, n) or len(self.theta_table) not in (0, n):
            raise ChannelParamsError("dist_table_m, k_factor_db_table and theta_table must have equal lengths")
        if any(len(t) != 3 for t in self.theta_table) or len(self.theta_blocked) not in (0, 3):
            raise ChannelParamsError("theta_table rows and theta_blocked must have 3 entries (GR, s, d)")
        if self.placement not in ("uniform", "lidar"):
            raise ChannelParamsError(f"placement must be 'uniform' or 'lidar', got {self.placement!r}")
        if len(self.v_dyn_default) != 3:
            raise ChannelParamsError("v_dyn_default must have 3 components")

    # ---- (de)serialisation -------------------------------------------------------------------
    def to_dict(self) -> dict:
        d = asdict(self)
        d["v_dyn_default"] = list(self.v_dyn_default)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ChannelParams":
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ChannelParamsError(f"unknown channel parameter(s): {sorted(unknown)}")
        try:
            return cls(**d)
        except TypeError as exc:
            raise ChannelParamsError(f"bad channel parameters: {exc}") from None

    @classmethod
    def load(cls, vtd: str = "medium", path: str | Path | None = None) -> "ChannelParams":
        """The fitted block of one VTD; defaults (``fitted=False``) if no file exists and no path was given."""
        p = Path(path) if path is not None else PARAMS_PATH
        if not p.exists():
            if path is not None:
                raise ChannelParamsError(f"{p}: no such parameter file (run `somv2v channel fit`)")
            return cls()
        try:
            doc = json.loads(p.read_text())
        except (OSError, ValueError) as exc:   # ValueError: JSONDecodeError, UnicodeDecodeError (not text)
            raise ChannelParamsError(f"{p}: cannot read channel parameters: {exc}") from None
        blocks = doc.get("vtd", {}) if isinstance(doc, dict) else None
        if not isinstance(blocks, dict):
            raise ChannelParamsError(f"{p}: not a channel parameter file (a map with a \"vtd\" map of blocks)")
        if vtd not in blocks:
            raise ChannelParamsError(f"{p}: no parameters for VTD {vtd!r} (have {sorted(map(str, blocks))})")
        if not isinstance(blocks[vtd], dict):
            raise ChannelParamsError(f"{p}: the {vtd!r} block is not a map")
        try:
            return cls.from_dict(blocks[vtd])
        except ChannelParamsError as exc:
            raise ChannelParamsError(f"{p} ({vtd}): {exc}") from None


def save_params(blocks: dict[str, ChannelParams], path: str | Path = PARAMS_PATH, meta: dict | None = None) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    doc = {"version": 1, "meta": meta or {}, "vtd": {k: v.to_dict() for k, v in blocks.items()}}
    p.write_text(json.dumps(doc, indent=2, sort_keys=False) + "\n")
    return p
