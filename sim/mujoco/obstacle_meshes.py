"""Obstacle blocks of the MuJoCo exploration scene as meshes generated in code (docs/EXPLORATION.md, MuJoCo).

Each block of a 2-D layout, a rectangle [x0, y0, x1, y1], becomes one closed
triangle mesh whose footprint is exactly that rectangle, so the ground-truth
occupancy stays the 2-D layout's (a tile is occupied when its centre lies in the
rectangle, :func:`sim.exploration.rasterize`). The mesh is a height field over
a grid on the rectangle, with vertical walls down to a flat bottom at z = 0:

- ``flat``: a flat roof at the block's height h;
- ``bevelled``: the roof's edges chamfered, falling to (1 − ``bevel_drop``)·h over
  ``bevel`` metres from each side;
- ``gable``: a ridge at h along the longer side, eaves at ``eave_fraction``·h;
- ``rough``: a grid of roof vertices ``rough_spacing`` apart, each at
  h·(1 − ``rough_amplitude``·u), u ~ U(0, 1) (rubble, machinery, vegetation).

The height h of each block is uniform in ``height_range``, the shape uniform
among ``shapes``, drawn by :func:`sample_blocks` from the environment's seeded
generator. Every roof point stays at least min(1 − bevel_drop, eave_fraction,
1 − rough_amplitude)·h above the ground (0.3 m for the defaults), above the
reading's 0.25 m threshold, so a wrong tile comes from how the block is seen
(walls, occlusion, pose, depth noise), never from a roof below the threshold.
All functions are pure; :func:`add_obstacles` puts the meshes into a ``mujoco.MjSpec``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.mujoco import assets

OBSTACLE_SHAPES: tuple[str, ...] = ("flat", "bevelled", "gable", "rough")
"""Roof shapes of the obstacle meshes."""

OBSTACLE_RGBA = (0.55, 0.45, 0.35, 1.0)
"""Colour of the obstacle meshes (concrete-brown, unlike the grass and every landmark colour)."""


@dataclass(frozen=True)
class ObstacleMeshConfig:
    """How obstacle meshes are drawn and shaped.

    Attributes:
        height_range: Block heights h are uniform in [lo, hi], metres (below the
            camera's 6 m altitude minus its near plane).
        shapes: Roof shapes drawn from, uniformly (a subset of :data:`OBSTACLE_SHAPES`).
        bevel: Width of the ``bevelled`` chamfer, metres (at most a quarter of the
            block's shorter side).
        bevel_drop: Share of h the chamfer falls at the block's edge, in [0, 1).
        eave_fraction: Height of the ``gable`` eaves as a share of h, in (0, 1].
        rough_amplitude: Largest drop of a ``rough`` roof vertex as a share of h, in [0, 1).
        rough_spacing: Spacing of the ``rough`` roof grid, metres.

    """

    height_range: tuple[float, float] = (0.5, 3.0)
    shapes: tuple[str, ...] = OBSTACLE_SHAPES
    bevel: float = 0.3
    bevel_drop: float = 0.3
    eave_fraction: float = 0.6
    rough_amplitude: float = 0.25
    rough_spacing: float = 0.5

    def __post_init__(self) -> None:
        lo, hi = self.height_range
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo <= hi):
            raise ValueError(f"ObstacleMeshConfig.height_range must be (lo, hi) with 0 < lo <= hi m, got {(lo, hi)}")
        if not self.shapes or any(s not in OBSTACLE_SHAPES for s in self.shapes):
            raise ValueError(f"ObstacleMeshConfig.shapes must be a non-empty subset of {list(OBSTACLE_SHAPES)}")
        for name in ("bevel", "rough_spacing"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"ObstacleMeshConfig.{name} must be > 0 metres, got {value!r}")
        for name in ("bevel_drop", "rough_amplitude"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value < 1.0):
                raise ValueError(f"ObstacleMeshConfig.{name} must be in [0, 1), got {value!r}")
        if not (math.isfinite(self.eave_fraction) and 0.0 < self.eave_fraction <= 1.0):
            raise ValueError(f"ObstacleMeshConfig.eave_fraction must be in (0, 1], got {self.eave_fraction!r}")

    @property
    def lowest_roof_share(self) -> float:
        """Lowest roof point of any shape as a share of the block's height."""
        shares = {"flat": 1.0, "bevelled": 1.0 - self.bevel_drop, "gable": self.eave_fraction}
        shares["rough"] = 1.0 - self.rough_amplitude
        return min(shares[s] for s in self.shapes)


@dataclass(frozen=True)
class ObstacleBlock:
    """One obstacle: its footprint rectangle, height and roof shape.

    Attributes:
        rect: Footprint [x0, y0, x1, y1], metres.
        height: Highest roof point h, metres.
        shape: One of :data:`OBSTACLE_SHAPES`.
        seed: Seed of the ``rough`` roof's vertex draws (unused by the other shapes).

    """

    rect: tuple[float, float, float, float]
    height: float
    shape: str
    seed: int = 0


def sample_blocks(
    rng: np.random.Generator, obstacles: np.ndarray, config: ObstacleMeshConfig | None = None
) -> list[ObstacleBlock]:
    """Heights, shapes and roof seeds for a layout's rectangles (K, 4), in that draw order.

    Raises:
        ValueError: For rectangles that are not (K, 4).

    """
    config = config or ObstacleMeshConfig()
    rects = np.asarray(obstacles, dtype=float).reshape(-1, 4)
    k = len(rects)
    heights = rng.uniform(*config.height_range, size=k)
    shapes = rng.integers(0, len(config.shapes), size=k)
    seeds = rng.integers(0, 2**31, size=k)
    return [
        ObstacleBlock(tuple(float(v) for v in r), float(h), config.shapes[int(s)], int(sd))
        for r, h, s, sd in zip(rects, heights, shapes, seeds, strict=True)
    ]


def _grid_lines(half: float, extra: list[float], spacing: float | None) -> np.ndarray:
    """Sorted grid coordinates in [−half, half] with the given extra lines (and a regular grid)."""
    lines = [-half, half, *[e for e in extra if -half < e < half]]
    if spacing is not None:
        n = max(1, round(2 * half / spacing))
        lines.extend(np.linspace(-half, half, n + 1).tolist())
    return np.unique(np.round(np.array(lines), 9))


def roof_grid(block: ObstacleBlock, config: ObstacleMeshConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grid coordinates (relative to the footprint's centre) and roof heights of a block.

    Returns:
        ``(xs (nx,), ys (ny,), z (ny, nx))``, metres.

    """
    x0, y0, x1, y1 = block.rect
    hx, hy = (x1 - x0) / 2.0, (y1 - y0) / 2.0
    h = block.height
    if block.shape == "flat":
        xs, ys = _grid_lines(hx, [], None), _grid_lines(hy, [], None)
        return xs, ys, np.full((len(ys), len(xs)), h)
    if block.shape == "bevelled":
        b = min(config.bevel, 0.5 * min(hx, hy))
        xs, ys = _grid_lines(hx, [-hx + b, hx - b], None), _grid_lines(hy, [-hy + b, hy - b], None)
        gx, gy = np.meshgrid(xs, ys)
        edge = np.minimum(hx - np.abs(gx), hy - np.abs(gy))
        return xs, ys, h * (1.0 - config.bevel_drop * np.clip(1.0 - edge / b, 0.0, 1.0))
    if block.shape == "gable":
        xs, ys = _grid_lines(hx, [0.0], None), _grid_lines(hy, [0.0], None)
        gx, gy = np.meshgrid(xs, ys)
        # The ridge runs along the longer side; the roof falls across the shorter one.
        across, half = (np.abs(gy), hy) if hx >= hy else (np.abs(gx), hx)
        eave = config.eave_fraction * h
        return xs, ys, eave + (h - eave) * (1.0 - across / half)
    if block.shape == "rough":
        xs = _grid_lines(hx, [], config.rough_spacing)
        ys = _grid_lines(hy, [], config.rough_spacing)
        drop = np.random.default_rng(block.seed).uniform(0.0, 1.0, size=(len(ys), len(xs)))
        z = h * (1.0 - config.rough_amplitude * drop)
        z.flat[np.argmin(drop)] = h  # the block's height is its highest point
        return xs, ys, z
    raise ValueError(f"unknown obstacle shape {block.shape!r}; choose from {list(OBSTACLE_SHAPES)}")


def heightfield_mesh(xs: np.ndarray, ys: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A closed, outward-wound triangle mesh: roof z (ny, nx) over the grid, walls, bottom at 0.

    Returns:
        ``(vertices (2·nx·ny, 3), faces (f, 3))``: roof vertices first (row-major,
        y-major), then the same grid at z = 0.

    """
    nx, ny = len(xs), len(ys)
    gx, gy = np.meshgrid(xs, ys)
    top = np.stack([gx.ravel(), gy.ravel(), np.asarray(z, dtype=float).ravel()], axis=1)
    bottom = top * np.array([1.0, 1.0, 0.0])
    n = nx * ny
    idx = np.arange(n).reshape(ny, nx)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    roof = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])  # counter-clockwise from above
    floor = roof[:, ::-1] + n  # clockwise from above: facing down
    # The boundary loop, counter-clockwise seen from above; each edge p -> q gets an outward wall quad.
    loop = np.concatenate([idx[0, :], idx[1:, -1], idx[-1, -2::-1], idx[-2:0:-1, 0]])
    p, q = loop, np.roll(loop, -1)
    walls = np.concatenate([np.stack([p + n, q + n, q], 1), np.stack([p + n, q, p], 1)])
    return np.concatenate([top, bottom]), np.concatenate([roof, floor, walls]).astype(np.int64)


def block_mesh(block: ObstacleBlock, config: ObstacleMeshConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The block's mesh, vertices relative to its footprint's centre on the ground: ``(vertices, faces)``."""
    return heightfield_mesh(*roof_grid(block, config or ObstacleMeshConfig()))


def add_obstacles(spec: mujoco.MjSpec, blocks: list[ObstacleBlock], config: ObstacleMeshConfig | None = None) -> None:
    """Add block k as mesh :func:`~sim.mujoco.assets.obstacle_mesh` and geom :func:`~sim.mujoco.assets.obstacle_geom`.

    The geoms are in the world group (the downward camera sees them), without
    contacts, at the footprint's centre on the ground.
    """
    config = config or ObstacleMeshConfig()
    if blocks and assets.OBSTACLE_MATERIAL not in [m.name for m in spec.materials]:
        spec.add_material(name=assets.OBSTACLE_MATERIAL, rgba=list(OBSTACLE_RGBA))
    for k, block in enumerate(blocks):
        verts, faces = block_mesh(block, config)
        spec.add_mesh(
            name=assets.obstacle_mesh(k),
            uservert=verts.ravel().tolist(),
            userface=faces.ravel().tolist(),
            inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_EXACT,
        )
        x0, y0, x1, y1 = block.rect
        spec.worldbody.add_geom(
            name=assets.obstacle_geom(k),
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=assets.obstacle_mesh(k),
            pos=[(x0 + x1) / 2.0, (y0 + y1) / 2.0, 0.0],
            material=assets.OBSTACLE_MATERIAL,
            group=assets.GROUP_WORLD,
            contype=0,
            conaffinity=0,
        )
