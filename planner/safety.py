"""The safety envelope's geometry: how close the UAVs come to one another, to the fence and
to the altitude band, over sampled trajectories or at one instant.

Pure numpy. Positions are ENU metres above the origin; a fence is an inclusion polygon
(the vehicles stay inside) and exclusion polygons and circles (they stay out). Margins are
signed: positive inside the envelope, negative outside, in metres.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

Polygon = tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class Envelope:
    """``separation_min`` m (3-D, between any two UAVs; 0: not kept); ``alt_min``,
    ``alt_max`` m above the origin (None: no bound); ``inclusion``: the fence polygon
    (empty: no fence); ``exclusions``: polygons; ``circles``: ``(x, y, radius)`` kept out
    of."""

    separation_min: float = 0.0
    alt_min: float | None = None
    alt_max: float | None = None
    inclusion: Polygon = ()
    exclusions: tuple[Polygon, ...] = ()
    circles: tuple[tuple[float, float, float], ...] = ()

    @property
    def active(self) -> bool:
        """Whether the envelope bounds anything."""
        return self.separation_min > 0.0 or self.fenced or self.banded

    @property
    def fenced(self) -> bool:
        return bool(self.inclusion or self.exclusions or self.circles)

    @property
    def banded(self) -> bool:
        return self.alt_min is not None or self.alt_max is not None


@dataclass(frozen=True)
class Closest:
    """The least separation: ``distance`` m between ``pair`` (indices) at ``t``."""

    distance: float
    pair: tuple[int, int]
    t: float


@dataclass(frozen=True)
class Margin:
    """The least margin to the fence or the band: ``margin`` m (negative: outside) of
    UAV ``index`` at ``t``, to ``edge`` (what it is nearest: ``"fence edge 3"``,
    ``"exclusion 1"``, ``"circle 2"``, ``"alt_min"``, ``"alt_max"``)."""

    margin: float
    index: int
    t: float
    edge: str


def closest_pair(t: np.ndarray, pos: np.ndarray) -> Closest | None:
    """The least 3-D distance between any two of ``pos`` (S, N, 3) over the samples at
    ``t`` (S,); None for fewer than two UAVs or no sample."""
    s_count, n = pos.shape[0], pos.shape[1]
    if n < 2 or s_count == 0:
        return None
    i, j = np.triu_indices(n, 1)
    best = (np.inf, (0, 1), float(t[0]))
    # in blocks of samples: S * N^2 / 2 distances at once would be large for a long plan
    step = max(1, 2_000_000 // max(1, len(i)))
    for a in range(0, s_count, step):
        p = pos[a:a + step]
        d = np.linalg.norm(p[:, i] - p[:, j], axis=-1)  # (s, pairs)
        k = np.unravel_index(np.argmin(d), d.shape)
        if d[k] < best[0]:
            best = (float(d[k]), (int(i[k[1]]), int(j[k[1]])), float(t[a + k[0]]))
    return Closest(*best)


KD_TEAM = 32  # from this many points the closest pair is found with a k-d tree: at 1,024
# vehicles every pair made a flight's safety watch 36 ms a tick (36 % of a core at 10 Hz),
# the tree 1.1 ms (bench/safety_bench.py)


def nearest_pair(pos: np.ndarray) -> tuple[int, int, float]:
    """The closest two of ``pos`` (N, 3), N >= 2: their indices ``a < b`` and their 3-D
    distance (of pairs that tie, one)."""
    n = len(pos)
    if n < KD_TEAM:
        d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
        d[np.diag_indices(n)] = np.inf
        i, j = np.unravel_index(np.argmin(d), d.shape)
        return int(i), int(j), float(d[i, j])
    from scipy.spatial import cKDTree

    dist, near = cKDTree(pos).query(pos, k=2)
    # a point's nearest is itself (distance 0) unless another coincides: then the other
    itself = near[:, 0] == np.arange(n)
    other = np.where(itself, near[:, 1], near[:, 0])
    gap = np.where(itself, dist[:, 1], dist[:, 0])
    k = int(np.argmin(gap))
    a, b = min(k, int(other[k])), max(k, int(other[k]))
    return a, b, float(np.linalg.norm(pos[a] - pos[b]))


@functools.lru_cache(maxsize=64)
def _edges(poly: Polygon) -> tuple[np.ndarray, ...]:
    """A polygon's edges, once per polygon (a flight looks at its fence ten times a
    second): their starts ``a`` and ends ``b`` (E, 2), ``ab = b - a``, the squared lengths
    (at least 1e-12) and ``b - a``'s components; read-only."""
    a = np.asarray(poly, float)
    b = np.roll(a, -1, axis=0)
    ab = b - a
    arrays = (a, b, ab, np.maximum((ab**2).sum(-1), 1e-12), b[:, 0] - a[:, 0],
              b[:, 1] - a[:, 1])
    for x in arrays:
        x.flags.writeable = False
    return arrays


def _inside(xy: np.ndarray, poly: Polygon) -> np.ndarray:
    """Whether each point of ``xy`` (M, 2) lies inside ``poly`` (even-odd rule)."""
    a, b, _, _, dx, dy = _edges(poly)
    x, y = xy[:, 0:1], xy[:, 1:2]
    crosses = (a[:, 1] > y) != (b[:, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        at = a[:, 0] + (y - a[:, 1]) * dx / dy
    return (np.count_nonzero(crosses & (x < at), axis=1) % 2) == 1


def _edge_distance(xy: np.ndarray, poly: Polygon) -> tuple[np.ndarray, np.ndarray]:
    """Each point's distance to the polygon's boundary (M,), and the nearest edge."""
    a, _, ab, length2, _, _ = _edges(poly)
    ap = xy[:, None, :] - a[None]  # (M, E, 2)
    u = np.clip((ap * ab).sum(-1) / length2, 0.0, 1.0)
    d = np.linalg.norm(ap - u[..., None] * ab, axis=-1)  # (M, E)
    k = np.argmin(d, axis=1)
    return d[np.arange(len(xy)), k], k


def margins(env: Envelope, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each point's least margin (M,) to the fence and the band, and what it is to
    (indices into :func:`edge_names`); ``pos`` (M, 3). +inf where nothing bounds."""
    m = len(pos)
    best = np.full(m, np.inf)
    what = np.zeros(m, int)
    first_exclusion = len(env.inclusion)
    first_circle = first_exclusion + len(env.exclusions)
    alt_min = first_circle + len(env.circles)

    def take(margin: np.ndarray, code: np.ndarray | int) -> None:
        better = margin < best
        best[better] = margin[better]
        what[better] = (code[better] if isinstance(code, np.ndarray) else code)

    xy = pos[:, :2]
    if env.inclusion:
        d, k = _edge_distance(xy, env.inclusion)
        take(np.where(_inside(xy, env.inclusion), d, -d), k)
    for n, poly in enumerate(env.exclusions):
        d, _ = _edge_distance(xy, poly)
        take(np.where(_inside(xy, poly), -d, d), first_exclusion + n)
    for n, (cx, cy, r) in enumerate(env.circles):
        take(np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) - r, first_circle + n)
    if env.alt_min is not None:
        take(pos[:, 2] - env.alt_min, alt_min)
    if env.alt_max is not None:
        take(env.alt_max - pos[:, 2], alt_min + 1)
    return best, what


@functools.lru_cache(maxsize=64)
def edge_names(env: Envelope) -> tuple[str, ...]:
    """What a margin can be to, in :func:`margins`' numbering."""
    return (*(f"fence edge {k + 1}" for k in range(len(env.inclusion))),
            *(f"exclusion {k + 1}" for k in range(len(env.exclusions))),
            *(f"circle {k + 1}" for k in range(len(env.circles))), "alt_min", "alt_max")


def least_margin(env: Envelope, t: np.ndarray, pos: np.ndarray) -> Margin | None:
    """The least margin to the fence and the band over ``pos`` (S, N, 3) at ``t`` (S,);
    None when the envelope bounds nothing."""
    if not (env.fenced or env.banded) or pos.size == 0:
        return None
    n = pos.shape[1]
    m, what = margins(env, pos.reshape(-1, 3))
    k = int(np.argmin(m))
    return Margin(float(m[k]), k % n, float(t[k // n]), edge_names(env)[what[k]])
