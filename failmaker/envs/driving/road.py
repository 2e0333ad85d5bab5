"""Road geometry of the driving world (docs/driving.md): the coast road's centre line, its lanes
and rocks, as NumPy segments (`Road`) and as a highway-env `RoadNetwork` (`highway_network`);
the reference trajectory Xi along it (`Reference`, `load_reference`, `careful_reference`); and
the rectangle test cars and rocks collide by (`rectangles_intersect`). envs/driving.py steps
the world on it.

Road frame: s is the arc length along the road's centre line, d the lateral offset, positive
to the left of the driving direction (highway-env's convention). Lanes are 4 m wide with centres
at d = +2 (left lane) and d = -2 (right lane, the reference lane); rocks sit beyond the right
edge (d < -4), the sea is beyond the left edge.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from failmaker.errors import ConfigError
from failmaker.io import write_text

# highway-env's Vehicle
CAR_LENGTH = 5.0
CAR_WIDTH = 2.0
MAX_SPEED = 40.0
LANE_WIDTH = 4.0

DEFAULT_REFERENCE = Path(__file__).resolve().parent / "data" / "coast_reference.csv"


# ---------------------------------------------------------------------------- road
@dataclass
class Segment:
    """A piece of the centre line: straight (kappa = 0) or an arc of signed curvature kappa."""

    s0: float  # arc length at its start
    length: float
    x0: float
    y0: float
    heading0: float
    kappa: float  # +: turning left

    def frame(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Local (s, d) of points, s from the segment's start (unbounded beyond its ends)."""
        if self.kappa == 0.0:
            dx, dy = x - self.x0, y - self.y0
            c, s = math.cos(self.heading0), math.sin(self.heading0)
            return dx * c + dy * s, -dx * s + dy * c
        R, sign = self.radius, self.sign
        cx, cy = self.center
        dphi = _wrap(np.arctan2(y - cy, x - cx) - self.phase0)  # highway-env's wrap_to_pi
        r = np.hypot(x - cx, y - cy)
        return sign * dphi * R, sign * (R - r)

    # arc geometry (curves only): radius, turn sign (+1 left), centre, polar angle at the start
    @property
    def radius(self) -> float:
        return 1.0 / abs(self.kappa)

    @property
    def sign(self) -> float:
        return 1.0 if self.kappa > 0 else -1.0

    @property
    def phase0(self) -> float:
        return self.heading0 - self.sign * math.pi / 2

    @property
    def center(self) -> tuple[float, float]:
        R, sign = self.radius, self.sign
        return (self.x0 - sign * R * math.sin(self.heading0), self.y0 + sign * R * math.cos(self.heading0))

    def point(self, s: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World (x, y, road heading) at local (s, d)."""
        h = self.heading0 + self.kappa * s
        if self.kappa == 0.0:
            c, sn = math.cos(self.heading0), math.sin(self.heading0)
            return self.x0 + s * c - d * sn, self.y0 + s * sn + d * c, h
        cx, cy = self.center
        phi = self.phase0 + self.kappa * s
        r = self.radius - self.sign * d
        return cx + r * np.cos(phi), cy + r * np.sin(phi), h


class Road:
    """The centre line as segments, with vectorized road-frame queries (the NumPy side of
    `highway_network`, which builds the same road out of highway-env lanes)."""

    def __init__(self, cfg: Any):  # a DrivingConfig (envs/driving.py): road, curve_radius, rock_*, goal_margin
        self.cfg = cfg
        segs: list[Segment] = []
        s, x, y, h = 0.0, 0.0, 0.0, 0.0
        for kind, v in cfg.road:
            if kind == "straight":
                seg = Segment(s, v, x, y, h, 0.0)
            else:
                ang = math.radians(v)
                seg = Segment(s, abs(ang) * cfg.curve_radius, x, y, h, math.copysign(1.0 / cfg.curve_radius, ang))
            segs.append(seg)
            x, y, h = (float(u) for u in seg.point(np.float64(seg.length), np.float64(0.0)))
            s += seg.length
        self.segments = segs
        self.length = s
        self.s_starts = np.array([g.s0 for g in segs])
        self.kappas = np.array([g.kappa for g in segs])
        self.headings0 = np.array([g.heading0 for g in segs])
        # rocks along the right edge, every rock_spacing of centre-line arc length
        rs = np.arange(cfg.rock_spacing / 2, s, cfg.rock_spacing)
        rx, ry, rh = self.point(rs, np.full_like(rs, -cfg.rock_offset))
        self.rock_s, self.rock_x, self.rock_y, self.rock_h = rs, rx, ry, rh

    def frame(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(s, d, road heading, curvature of the centre line) of points of any shape."""
        best_cost = None
        for k, g in enumerate(self.segments):
            ls, ld = g.frame(x, y)
            lo = -np.inf if k == 0 else 0.0
            hi = np.inf if k == len(self.segments) - 1 else g.length
            outside = np.maximum(lo - ls, 0.0) + np.maximum(ls - hi, 0.0)
            cost = outside * 1e3 + np.abs(ld)
            if best_cost is None:
                best_cost, s, d, kk = cost, g.s0 + ls, ld, np.full(np.shape(x), k)
            else:
                take = cost < best_cost
                best_cost = np.where(take, cost, best_cost)
                s = np.where(take, g.s0 + ls, s)
                d = np.where(take, ld, d)
                kk = np.where(take, k, kk)
        kappa = self.kappas[kk]
        return s, d, self.headings0[kk] + kappa * (s - self.s_starts[kk]), kappa

    def curvature(self, s: np.ndarray) -> np.ndarray:
        k = np.clip(np.searchsorted(self.s_starts, s, side="right") - 1, 0, len(self.segments) - 1)
        return self.kappas[k]

    def point(self, s: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = np.asarray(s, dtype=float)
        d = np.asarray(d, dtype=float)
        k = np.clip(np.searchsorted(self.s_starts, s, side="right") - 1, 0, len(self.segments) - 1)
        x = np.empty(s.shape)
        y = np.empty(s.shape)
        h = np.empty(s.shape)
        for j, g in enumerate(self.segments):
            m = k == j
            if m.any():
                x[m], y[m], h[m] = g.point(s[m] - g.s0, d[m])
        return x, y, h


def highway_network(road: Road):
    """The same road as a highway-env RoadNetwork (two lanes per piece) plus its rocks as
    highway-env Obstacles: used by highway-env vehicle players and by the cross-checks."""
    from highway_env.road.lane import CircularLane, LineType, StraightLane
    from highway_env.road.road import RoadNetwork
    from highway_env.vehicle.objects import Obstacle

    net = RoadNetwork()
    C, S, N = LineType.CONTINUOUS_LINE, LineType.STRIPED, LineType.NONE
    for k, g in enumerate(road.segments):
        a, b = f"n{k}", f"n{k + 1}"
        for lane, off in enumerate((LANE_WIDTH / 2, -LANE_WIDTH / 2)):  # lane 0 left, lane 1 right
            lines = [C, S] if lane == 0 else [N, C]
            if g.kappa == 0.0:
                x0, y0, _ = g.point(np.float64(0.0), np.float64(off))
                x1, y1, _ = g.point(np.float64(g.length), np.float64(off))
                net.add_lane(a, b, StraightLane([x0, y0], [x1, y1], width=LANE_WIDTH, line_types=lines))
            else:
                # highway-env: clockwise=True means phase increasing (a left turn in x-right, y-up)
                net.add_lane(
                    a,
                    b,
                    CircularLane(
                        list(g.center),
                        g.radius - g.sign * off,
                        g.phase0,
                        g.phase0 + g.kappa * g.length,
                        clockwise=g.sign > 0,
                        width=LANE_WIDTH,
                        line_types=lines,
                    ),
                )
    rocks = [Obstacle(None, [x, y], heading=h) for x, y, h in zip(road.rock_x, road.rock_y, road.rock_h)]
    for r in rocks:
        r.LENGTH = r.WIDTH = road.cfg.rock_size
        r.diagonal = math.hypot(r.LENGTH, r.WIDTH)
    return net, rocks


# ----------------------------------------------------------------------- reference
@dataclass
class Reference:
    """Xi: the demonstration (t, x, y, yaw, speed) and its road-frame view."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    speed: np.ndarray
    s: np.ndarray
    d: np.ndarray
    yaw_offset: np.ndarray  # yaw - road heading
    source: str

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def at_time(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s_ref(t), v_ref(t)); held at the end."""
        return np.interp(t, self.t, self.s), np.interp(t, self.t, self.speed)

    def along(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(d_ref(s), v_ref(s), yaw offset(s)) of the path at arc length s."""
        return (np.interp(s, self.s, self.d), np.interp(s, self.s, self.speed), np.interp(s, self.s, self.yaw_offset))


def load_reference(path: str | Path, road: Road) -> Reference:
    """Read a demonstration CSV with columns t, x, y, yaw, speed (a header row names them)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"reference trajectory {path} not found")
    try:
        with path.open(newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ConfigError(f"reference trajectory {path}: cannot read it as CSV ({exc})") from None
    need = ("t", "x", "y", "yaw", "speed")
    if not rows or any(c not in rows[0] for c in need):
        raise ConfigError(f"reference trajectory {path}: needs a header with columns {', '.join(need)}")
    try:
        cols = {c: np.array([float(r[c]) for r in rows]) for c in need}
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"reference trajectory {path}: a value is not a number ({exc})") from None
    if len(rows) < 2 or not all(np.all(np.isfinite(v)) for v in cols.values()):
        raise ConfigError(f"reference trajectory {path}: needs >= 2 rows of finite numbers")
    if np.any(np.diff(cols["t"]) <= 0):
        raise ConfigError(f"reference trajectory {path}: t must increase strictly")
    s, d, h, _ = road.frame(cols["x"], cols["y"])
    if np.any(np.diff(s) <= 0):
        raise ConfigError(f"reference trajectory {path}: it must move forward along the road (s increasing)")
    if np.any(np.abs(d) > LANE_WIDTH):
        raise ConfigError(f"reference trajectory {path}: it leaves the road (|d| > {LANE_WIDTH} m)")
    off = _wrap(cols["yaw"] - h)
    return Reference(cols["t"] - cols["t"][0], cols["x"], cols["y"], cols["yaw"], cols["speed"], s, d, off, str(path))


def careful_reference(
    road: Road,
    s_start: float = 30.0,
    v_max: float = 15.0,
    lateral_accel: float = 2.5,
    accel: float = 1.0,
    decel: float = 1.5,
    dt: float = 0.1,
) -> list[tuple[float, ...]]:
    """A careful human's drive along the right lane's centre: at most v_max, at most
    `lateral_accel` in curves, gentle speed changes (tools/make_reference.py writes it)."""
    s_goal = road.length - road.cfg.goal_margin
    ds = 0.1
    s = np.arange(s_start, s_goal + ds, ds)
    d = np.full_like(s, -LANE_WIDTH / 2)
    kappa = road.curvature(s)
    k_lane = np.abs(kappa / (1.0 - kappa * d))
    v = np.minimum(v_max, np.sqrt(lateral_accel / np.maximum(k_lane, 1e-9)))
    for i in range(1, len(s)):  # limited acceleration forward, limited braking backward
        v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + 2 * accel * ds))
    for i in range(len(s) - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * decel * ds))
    t = np.concatenate([[0.0], np.cumsum(2 * ds / (v[1:] + v[:-1]))])
    ts = np.arange(0.0, t[-1], dt)
    ss = np.interp(ts, t, s)
    vs = np.interp(ts, t, v)
    x, y, h = road.point(ss, np.full_like(ss, -LANE_WIDTH / 2))
    return [
        (round(float(a), 3), round(float(b), 4), round(float(c), 4), round(float(e), 5), round(float(f), 4))
        for a, b, c, e, f in zip(ts, x, y, h, vs)
    ]


def write_reference_csv(path: Path, rows: list[tuple[float, ...]]) -> None:
    buf = ["t,x,y,yaw,speed"] + [",".join(repr(v) for v in r) for r in rows]
    write_text(Path(path), "\n".join(buf) + "\n")


# -------------------------------------------------------------------- collisions
def _corners(x, y, h, length, width):
    """(..., 4) corner coordinates of rectangles centred at (x, y) with heading h."""
    c, s = np.cos(h), np.sin(h)
    lx = np.array([-1, -1, 1, 1]) * length / 2
    ly = np.array([-1, 1, 1, -1]) * width / 2
    cx = x[..., None] + c[..., None] * lx - s[..., None] * ly
    cy = y[..., None] + s[..., None] * lx + c[..., None] * ly
    return cx, cy


def rectangles_intersect(x1, y1, h1, l1, w1, x2, y2, h2, l2, w2) -> np.ndarray:
    """Separating-axis test of two rectangles (broadcast arrays): highway-env's
    `are_polygons_intersecting` "intersecting" flag, touching counts. On each of the four
    axes (both rectangles' length and width directions) the centres' distance is compared
    with the sum of the two projected half-extents, which equals comparing corner projections."""
    dx, dy = np.subtract(x2, x1), np.subtract(y2, y1)
    c1, s1, c2, s2 = np.cos(h1), np.sin(h1), np.cos(h2), np.sin(h2)
    cd, sd = np.abs(c1 * c2 + s1 * s2), np.abs(s1 * c2 - c1 * s2)  # |cos|, |sin| of h2 - h1
    a1, b1, a2, b2 = l1 / 2, w1 / 2, l2 / 2, w2 / 2
    sep = np.abs(dx * c1 + dy * s1) > a1 + a2 * cd + b2 * sd  # rectangle 1's length axis
    sep |= np.abs(-dx * s1 + dy * c1) > b1 + a2 * sd + b2 * cd  # its width axis
    sep |= np.abs(dx * c2 + dy * s2) > a2 + a1 * cd + b1 * sd  # rectangle 2's length axis
    sep |= np.abs(-dx * s2 + dy * c2) > b2 + a1 * sd + b1 * cd
    return ~sep


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi
