"""The map side of joint exploration and landmark localization, as pure batched array math.

The area [0, size]² is cut into unit tiles (``tile`` metres a side). Each tile j has a
centre p^(j), a true occupancy m^(j) ∈ {−1 (free), 1 (occupied)}, a scalar Kalman
estimate of m^(j) from measurements z = m^(j) + v (v ~ N(0, σ²)) of the tiles whose
centre lies inside the hard FoV, and the soft information Ȳ^(j) ← Ȳ^(j) + ξ^(j)/σ² with
ξ^(j) = 1 − Φ(d(q(x, p^(j)), F)) from :func:`sim.fov.soft_visibility`, the FoV of the
landmarks. The map reward is the log-det gain of the diagonal information,
r_map = Σ_j log(Ȳ'^(j) / Ȳ^(j)). See docs/METHOD.md §8 for the method and
docs/EXPLORATION.md for the choices made here.

Map arrays are stored flat, tile index j = row · W + column, row i ↔ y ∈ [i, i + 1)·tile,
column ↔ x; every function broadcasts over leading batch dimensions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.config import SensorConfig, check_positive, check_positive_int
from sim.fov import in_fov, soft_visibility
from sim.information import kalman_mean_update


@dataclass(frozen=True)
class MapConfig:
    """The tiled map and its sensor.

    Attributes:
        size: Side of the square area [0, size]², metres.
        tile: Side of a tile, metres; ``size / tile`` must be a whole number.
        sigma: Std of the occupancy measurement noise v (occupancy units).
        prior_info: Initial information of each tile, Ȳ₀ (and of its Kalman estimate).
            1 is the inverse variance of the uniform prior over m ∈ {−1, 1}.
        blocks: Inclusive range of the number of rectangular obstacle blocks per layout.
        block_tiles: Inclusive range of a block's width and height, in tiles (at most the map's side).

    """

    size: float = 30.0
    tile: float = 1.0
    sigma: float = 0.5
    prior_info: float = 1.0
    blocks: tuple[int, int] = (2, 5)
    block_tiles: tuple[int, int] = (2, 6)

    def __post_init__(self) -> None:
        if not (isinstance(self.tile, (int, float)) and math.isfinite(self.tile) and self.tile > 0):
            raise ValueError(f"tile size must be a finite number > 0 metres, got {self.tile!r}")
        check_positive("size", self.size)
        check_positive("sigma", self.sigma)
        check_positive("prior_info", self.prior_info)
        ratio = self.size / self.tile
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"size / tile must be a whole number of tiles, got {self.size} / {self.tile}")
        lo, hi = self.blocks
        if isinstance(lo, bool) or not isinstance(lo, int) or lo < 0 or hi < lo:
            raise ValueError(f"blocks must be a range (lo, hi) with 0 <= lo <= hi, got {self.blocks!r}")
        lo, hi = self.block_tiles
        check_positive_int("block_tiles[0]", lo)
        if hi < lo:
            raise ValueError(f"block_tiles must be a range (lo, hi) with 1 <= lo <= hi, got {self.block_tiles!r}")

    @property
    def side(self) -> int:
        """Tiles along each axis (H = W)."""
        return round(self.size / self.tile)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the map image."""
        return self.side, self.side

    @property
    def n_tiles(self) -> int:
        """Number of tiles n_m = H · W."""
        return self.side * self.side

    @property
    def measurement_info(self) -> float:
        """Information of one occupancy measurement, 1/σ²."""
        return 1.0 / self.sigma**2

    def info_limit(self, horizon: int) -> float:
        """Largest Ȳ reachable in ``horizon`` steps (ξ ≤ 1 a step)."""
        return self.prior_info + horizon * self.measurement_info


def tile_centres(config: MapConfig) -> np.ndarray:
    """Centres p^(j) of all tiles, (n_m, 2) as (x, y), flat in row-major (y-major) order."""
    c = (np.arange(config.side) + 0.5) * config.tile
    ys, xs = np.meshgrid(c, c, indexing="ij")
    return np.stack([xs.ravel(), ys.ravel()], axis=-1)


def tile_visibility(agent: np.ndarray, centres: np.ndarray, sensor: SensorConfig) -> np.ndarray:
    """ξ^(j) = 1 − Φ(d(q(x, p^(j)), F)) for agents (..., 2) and tile centres (n_m, 2) -> (..., n_m)."""
    return soft_visibility(agent, centres, sensor)


def tiles_in_fov(agent: np.ndarray, centres: np.ndarray, sensor: SensorConfig) -> np.ndarray:
    """Tiles whose centre is inside the hard FoV, bool (..., n_m): those the sensor measures."""
    return in_fov(agent, centres, sensor)


def map_kalman_update(
    mean: np.ndarray, kf_info: np.ndarray, z: np.ndarray, measured: np.ndarray, sigma: float
) -> tuple[np.ndarray, np.ndarray]:
    """Scalar Kalman update of the tile estimates m̂ from z = m + v for the measured tiles.

    K = 1 / (1 + σ² P), m̂ ← m̂ + K (z − m̂), P ← P + 1/σ² (only where ``measured``).

    Args:
        mean: Estimates m̂, (..., n_m).
        kf_info: Their information P (from real measurements only), (..., n_m).
        z: Measurements, (..., n_m) (read only where measured).
        measured: bool (..., n_m).
        sigma: Measurement noise std.

    Returns:
        ``(mean', kf_info')``.

    """
    new_mean = kalman_mean_update(mean[..., None], kf_info[..., None], z[..., None], measured, sigma**2)[..., 0]
    return new_mean, kf_info + measured / sigma**2


def map_information_update(map_info: np.ndarray, xi: np.ndarray, sigma: float) -> np.ndarray:
    """Ȳ ← Ȳ + ξ / σ² (the soft, differentiable information of every tile)."""
    return map_info + xi / sigma**2


def map_log_det_gain(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """r_map = log det Ȳ' − log det Ȳ = Σ_j log(Ȳ'^(j)/Ȳ^(j)) (diagonal Ȳ), (..., n_m) -> (...)."""
    return np.log1p((after - before) / before).sum(axis=-1)


def estimate_occupancy(mean: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Thresholded map: 1 (occupied) where m̂ > 0, −1 where m̂ ≤ 0, 0 where never measured."""
    return np.where(count > 0, np.where(mean > 0, 1, -1), 0).astype(np.int8)


def coverage(count: np.ndarray) -> np.ndarray:
    """Share of tiles measured at least once, (..., n_m) -> (...)."""
    return (np.asarray(count) > 0).mean(axis=-1)


def map_error(estimate: np.ndarray, occupancy: np.ndarray, observed_only: bool = False) -> np.ndarray:
    """Misclassified share of tiles, (..., n_m) -> (...).

    Args:
        estimate: Thresholded estimate (1, −1, 0 unknown), from :func:`estimate_occupancy`.
        occupancy: True occupancy (1, −1).
        observed_only: Count only the measured tiles (0 when none is). Otherwise every
            tile counts and an unknown tile is read as free (the prior's threshold side).

    """
    estimate = np.asarray(estimate)
    occupancy = np.asarray(occupancy)
    if not observed_only:
        return (np.where(estimate == 0, -1, estimate) != occupancy).mean(axis=-1)
    seen = estimate != 0
    wrong = ((estimate != occupancy) & seen).sum(axis=-1)
    return np.where(seen.any(axis=-1), wrong / np.maximum(seen.sum(axis=-1), 1), 0.0)


# -- obstacle layouts ------------------------------------------------------------------------
def validate_obstacles(obstacles: object, config: MapConfig) -> np.ndarray:
    """Check a layout of rectangles [[x0, y0, x1, y1], ...] (metres) inside the area.

    Raises:
        ValueError: For a wrong shape, non-finite numbers, an empty rectangle
            (x1 <= x0 or y1 <= y0) or a rectangle outside [0, size]².

    """
    arr = np.asarray(obstacles, dtype=float)
    if arr.size == 0:
        return np.zeros((0, 4))
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise ValueError(f"obstacles must be a list of [x0, y0, x1, y1] rectangles, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("obstacle rectangles must be finite")
    if np.any(arr[:, 2] <= arr[:, 0]) or np.any(arr[:, 3] <= arr[:, 1]):
        raise ValueError("each obstacle rectangle needs x1 > x0 and y1 > y0")
    if np.any(arr < 0.0) or np.any(arr > config.size):
        bad = np.flatnonzero(((arr < 0.0) | (arr > config.size)).any(axis=1)).tolist()
        raise ValueError(f"obstacle rectangles {bad} lie outside the area [0, {config.size}]²")
    return arr


def rasterize(obstacles: np.ndarray, config: MapConfig) -> np.ndarray:
    """True occupancy (n_m,) of a layout: 1 for tiles whose centre lies in a rectangle, else −1."""
    centres = tile_centres(config)
    occupied = np.zeros(config.n_tiles, dtype=bool)
    for x0, y0, x1, y1 in np.asarray(obstacles, dtype=float).reshape(-1, 4):
        occupied |= (centres[:, 0] >= x0) & (centres[:, 0] < x1) & (centres[:, 1] >= y0) & (centres[:, 1] < y1)
    return np.where(occupied, 1.0, -1.0)


def sample_obstacles(rng: np.random.Generator, config: MapConfig) -> np.ndarray:
    """Draw a layout: K ~ U{blocks} axis-aligned blocks, sides ~ U{block_tiles} tiles, tile-aligned.

    Each block's lower-left tile is uniform among the positions that keep it inside the
    area; blocks may overlap. Returns (K, 4) rectangles [x0, y0, x1, y1] in metres.
    """
    lo, hi = config.blocks
    k = int(rng.integers(lo, hi + 1))
    # Blocks never exceed the map (a small map clamps the side range).
    b_lo, b_hi = (min(b, config.side) for b in config.block_tiles)
    rects = np.zeros((k, 4))
    for i in range(k):
        w, h = rng.integers(b_lo, b_hi + 1, size=2)
        c0 = rng.integers(0, config.side - w + 1)
        r0 = rng.integers(0, config.side - h + 1)
        rects[i] = np.array([c0, r0, c0 + w, r0 + h], dtype=float) * config.tile
    return rects


def map_image(xi: np.ndarray, map_info: np.ndarray, config: MapConfig, horizon: int) -> np.ndarray:
    """The 2-channel map observation (ξ, Ȳ), float32 in [0, 1], stored flat: (..., 2 · H · W).

    Channel 0: ξ as is. Channel 1: log(Ȳ/Ȳ₀) / log(Ȳ_max/Ȳ₀), Ȳ_max = Ȳ₀ + horizon/σ², so an
    unseen tile reads 0 and a tile seen fully at every step reads 1 (a log scale, like the
    attention branch's log-information). The layout is (channel, row, column) flattened;
    :func:`unflatten_map` gives the (..., 2, H, W) image back. Flat because SB3 treats a
    3-D Box as a uint8 camera image (and its ``check_env`` warns about any other one).
    """
    top = np.log(config.info_limit(horizon) / config.prior_info)
    info = np.clip(np.log(map_info / config.prior_info) / top, 0.0, 1.0)
    return np.concatenate([xi, info], axis=-1).astype(np.float32)


def unflatten_map(flat: Any, shape: tuple[int, int]) -> Any:
    """(..., 2 · H · W) -> (..., 2, H, W) for numpy arrays and torch tensors alike."""
    return flat.reshape(*flat.shape[:-1], 2, *shape)
