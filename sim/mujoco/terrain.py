"""Terrain: a height-field ground with the landmarks resting on it.

The ground becomes a MuJoCo height field (``mjGEOM_HFIELD``) over the whole ground
square, from a procedural surface (a few smooth random waves, seeded) or a
greyscale image, scaled so that its heights span ``2 · amplitude`` and shifted so
that the take-off point (the origin) is at z = 0: the camera's altitude is over
the take-off point, and the depth varies over the view. Objects are placed on the
rendered surface (:func:`surface_height`, a ray cast onto the height field, so the
height is the triangulated surface's, not an interpolation of the grid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import mujoco
import numpy as np

from sim.mujoco import assets

WAVES = 6
"""Random plane waves summed into the procedural surface."""
BASE_THICKNESS = 0.5
"""Thickness of the height field's box below its lowest point, metres (MuJoCo's ``size[3]``)."""
RAY_HEIGHT = 1000.0
"""Height the placement ray starts from, metres (above any terrain)."""


@dataclass(frozen=True)
class TerrainConfig:
    """A height-field ground.

    Attributes:
        amplitude: Half the range of the heights, metres (0: the flat plane,
            the default world).
        wavelength: Typical wavelength of the procedural surface, metres.
        seed: Seed of the procedural surface.
        image: A greyscale image (PNG, JPEG) of the heights instead (black low,
            white high, stretched over the ground square); None: procedural.
        spacing: Grid spacing of the height field, metres.

    """

    amplitude: float = 0.0
    wavelength: float = 12.0
    seed: int = 0
    image: str | None = None
    spacing: float = 1.0

    def __post_init__(self) -> None:
        for name in ("amplitude", "wavelength", "spacing"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"TerrainConfig.{name} must be a finite number (metres), got {value!r}")
        if self.amplitude < 0 or self.wavelength <= 0 or self.spacing <= 0:
            raise ValueError(
                f"TerrainConfig needs amplitude >= 0, wavelength > 0 and spacing > 0 (metres), got "
                f"{self.amplitude}, {self.wavelength}, {self.spacing}"
            )
        if self.image is not None and not Path(self.image).is_file():
            raise ValueError(f"terrain image {self.image} does not exist")

    @property
    def flat(self) -> bool:
        """Whether this is the flat plane (no height field)."""
        return self.amplitude == 0.0


def as_terrain(value: float | TerrainConfig | None) -> TerrainConfig:
    """``terrain=`` of the environment: an amplitude in metres (procedural) or a :class:`TerrainConfig`."""
    if value is None:
        return TerrainConfig()
    if isinstance(value, TerrainConfig):
        return value
    return TerrainConfig(amplitude=float(value))


def height_grid(config: TerrainConfig, half_size: float) -> np.ndarray:
    """Heights (n, n), metres, on the grid over [−half, half]² (row i at y, column j at x), 0 at the origin.

    Raises:
        ValueError: For an image OpenCV cannot read.

    """
    n = int(round(2.0 * half_size / config.spacing)) + 1
    if n % 2 == 0:
        n += 1  # an odd grid has a node at the origin
    coords = np.linspace(-half_size, half_size, n)
    if config.image is not None:
        grey = cv2.imread(str(config.image), cv2.IMREAD_GRAYSCALE)
        if grey is None:
            raise ValueError(f"terrain image {config.image} is not a readable PNG or JPEG")
        # Image row 0 is the far (+y) edge, as seen from above.
        raw = cv2.resize(grey.astype(np.float64), (n, n), interpolation=cv2.INTER_LINEAR)[::-1]
    else:
        rng = np.random.default_rng(config.seed)
        x, y = np.meshgrid(coords, coords)
        raw = np.zeros((n, n))
        for _ in range(WAVES):
            angle = rng.uniform(0.0, 2.0 * np.pi)
            k = 2.0 * np.pi / (config.wavelength * rng.uniform(0.7, 1.4))
            raw += np.sin(k * (np.cos(angle) * x + np.sin(angle) * y) + rng.uniform(0.0, 2.0 * np.pi))
    span = float(raw.max() - raw.min())
    heights = np.zeros((n, n)) if span == 0 else (raw - raw.min()) / span * 2.0 * config.amplitude
    return heights - heights[n // 2, n // 2]


def add_terrain(spec: mujoco.MjSpec, config: TerrainConfig, half_size: float, material: str | None = None) -> None:
    """The ground as a height field named :data:`~sim.mujoco.assets.FLOOR_GEOM` (instead of the plane)."""
    heights = height_grid(config, half_size)
    low, high = float(heights.min()), float(heights.max())
    span = max(high - low, 1e-6)
    n = heights.shape[0]
    field = spec.add_hfield(name=assets.FLOOR_GEOM, size=[half_size, half_size, span, BASE_THICKNESS], nrow=n, ncol=n)
    field.userdata = ((heights - low) / span).ravel().tolist()
    spec.worldbody.add_geom(
        name=assets.FLOOR_GEOM,
        type=mujoco.mjtGeom.mjGEOM_HFIELD,
        hfieldname=assets.FLOOR_GEOM,
        pos=[0.0, 0.0, low],
        group=assets.GROUP_WORLD,
        **({"material": material} if material else {}),
    )


def terrain_heights(config: TerrainConfig, half_size: float, xy: np.ndarray) -> np.ndarray:
    """Height of the terrain's rendered surface under points (k, 2), metres (0 everywhere when flat)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if config.flat or len(xy) == 0:
        return np.zeros(len(xy))
    spec = mujoco.MjSpec()
    add_terrain(spec, config, half_size)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return surface_height(model, data, xy)


def terrain_record(config: TerrainConfig) -> dict:
    """A terrain as a scene manifest records it (its image by file name, the image beside the manifest)."""
    return {
        "amplitude": config.amplitude,
        "wavelength": config.wavelength,
        "seed": config.seed,
        "spacing": config.spacing,
        "image": None if config.image is None else Path(config.image).name,
    }


def surface_height(model: mujoco.MjModel, data: mujoco.MjData, xy: np.ndarray) -> np.ndarray:
    """Height of the ground (group 0) under each point (k, 2), metres; 0 where a ray misses it."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    groups = np.zeros(6, dtype=np.uint8)
    groups[assets.GROUP_WORLD] = 1
    out = np.zeros(len(xy))
    geom = np.zeros(1, dtype=np.int32)
    for i, (x, y) in enumerate(xy):
        dist = mujoco.mj_ray(model, data, np.array([x, y, RAY_HEIGHT]), np.array([0.0, 0.0, -1.0]), groups, 1, -1, geom)
        out[i] = RAY_HEIGHT - dist if dist >= 0 else 0.0
    return out
