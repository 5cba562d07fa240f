"""Distractors: objects in the scene that are no landmarks.

A distractor is rendered like a landmark (the downward camera sees it, it fills
the depth image, the RGB detector may find it) but it carries no landmark label:
the ground-truth segmentation leaves its pixels background, and a detection made
of its pixels counts as a false association
(:func:`sim.mujoco.sensor.false_associations`). The environment places the
distractors at every reset, drawn in the landmark area clear of the landmarks and
of each other (:func:`sim.mujoco.authoring.place_distractors`, from a generator
spawned off the episode's, so the rest of the episode is the one without
distractors), or at the fixed positions of an authored scene.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.mujoco import assets
from sim.mujoco.authoring import place_distractors
from sim.mujoco.catalog import CatalogEntry, resolve_objects
from sim.mujoco.config import SceneConfig
from sim.mujoco.scene import LandmarkObject, planar_radius


@dataclass(frozen=True)
class DistractorConfig:
    """The distractors of a scene.

    Attributes:
        count: Number of distractors (0: none).
        objects: Their catalog (library names, mesh files, folders; distractor k
            shows ``objects[k % len]``; its meshes that are no library shapes take
            :data:`~sim.mujoco.assets.DISTRACTOR_RGBA`); None: the landmarks' catalog
            (the very objects, so only their positions tell them apart).
        positions: Fixed positions ``((x, y), ...)``, metres, one per distractor
            (an authored scene's); None: drawn at every reset.
        yaws: Fixed headings, radians (with ``positions``; None: drawn at every reset).
        footprint: Scale the catalog's mesh files to this largest planar extent,
            metres (None: their own sizes).

    """

    count: int = 0
    objects: tuple[CatalogEntry, ...] | None = None
    positions: tuple[tuple[float, float], ...] | None = None
    yaws: tuple[float, ...] | None = None
    footprint: float | None = None

    def __post_init__(self) -> None:
        if isinstance(self.count, bool) or not isinstance(self.count, int) or self.count < 0:
            raise ValueError(f"the number of distractors must be an integer >= 0, got {self.count!r}")
        if self.objects is not None and (isinstance(self.objects, str) or not isinstance(self.objects, tuple)):
            raise ValueError(f"DistractorConfig.objects must be a tuple of catalog entries, got {self.objects!r}")
        if self.positions is not None:
            pos = np.asarray(self.positions, dtype=float)
            if pos.shape != (self.count, 2) or not np.all(np.isfinite(pos)):
                raise ValueError(f"distractor positions must be {self.count} finite (x, y) pairs, got {self.positions}")
        if self.yaws is not None and (self.positions is None or len(self.yaws) != self.count):
            raise ValueError("distractor yaws need fixed positions and one heading per distractor")


def as_distractor_config(value: int | DistractorConfig | None) -> DistractorConfig:
    """``distractors=`` of the environments: a count or a :class:`DistractorConfig`."""
    if value is None:
        return DistractorConfig()
    if isinstance(value, DistractorConfig):
        return value
    return DistractorConfig(count=value)


class DistractorSet:
    """The distractors of one environment: their objects, then (bound to a model) their bodies."""

    def __init__(
        self,
        config: DistractorConfig,
        landmark_objects: Sequence[LandmarkObject],
        scene: SceneConfig,
    ) -> None:
        """Resolve the distractor catalog (the landmarks' by default).

        Raises:
            ValueError: For a bad catalog (:func:`sim.mujoco.catalog.resolve_objects`).

        """
        self.config = config
        self._edge = scene.ground_half_size - 1.0
        if config.objects is None:
            self.objects = list(landmark_objects)
        else:
            own = {(o.name, o.file): o for o in landmark_objects}
            resolved = resolve_objects(config.objects, config.footprint, scene, assets.DISTRACTOR_RGBA)
            # A landmark object's own file among them is that very object (its colour too).
            self.objects = [own.get((o.name, o.file), o) for o in resolved]
        self._mocap = np.zeros(0, dtype=int)
        self._radii = np.zeros(0)
        self._landmark_radii = np.zeros(0)

    @property
    def count(self) -> int:
        """Number of distractors."""
        return self.config.count

    def initial_positions(self) -> np.ndarray:
        """Where the scene is built with them (their fixed positions, else in a row at the ground's edge)."""
        if self.config.positions is not None:
            return np.asarray(self.config.positions, dtype=float).reshape(-1, 2)
        row = np.clip(-self._edge + 2.0 * np.arange(self.count, dtype=float), -self._edge, self._edge)
        return np.stack([np.full(self.count, -self._edge), row], axis=1)

    def bind(self, model: mujoco.MjModel, n_landmarks: int) -> None:
        """Look up the distractors' mocap bodies and every object's planar radius in the compiled model."""

        def geom(name: str) -> int:
            return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)

        def mocap(name: str) -> int:
            return int(model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)])

        self._mocap = np.array([mocap(assets.distractor_body(k)) for k in range(self.count)], dtype=int)
        self._radii = np.array([planar_radius(model, geom(assets.distractor_geom(k))) for k in range(self.count)])
        self._landmark_radii = np.array(
            [planar_radius(model, geom(assets.landmark_geom(j))) for j in range(n_landmarks)]
        )

    def place(
        self,
        data: mujoco.MjData,
        rng: np.random.Generator,
        landmarks: np.ndarray,
        bound: float,
        height: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> np.ndarray:
        """Set the distractors' mocap poses for an episode; returns their positions (k, 2), metres.

        ``height(xy)`` gives the ground's height under positions (k, 2) (terrain; None: 0).

        Raises:
            ValueError: If the landmark area cannot hold them clear of the landmarks.

        """
        if self.count == 0:
            return np.zeros((0, 2))
        cfg = self.config
        if cfg.positions is not None:
            positions = np.asarray(cfg.positions, dtype=float)
        else:
            positions = place_distractors(rng, self.count, bound, landmarks, self._landmark_radii, self._radii)
        yaws = np.asarray(cfg.yaws, dtype=float) if cfg.yaws is not None else rng.uniform(0.0, 2.0 * np.pi, self.count)
        z = np.zeros(self.count) if height is None else height(positions)
        for k, (xy, yaw) in enumerate(zip(positions, yaws, strict=True)):
            data.mocap_pos[self._mocap[k]] = [xy[0], xy[1], z[k]]
            data.mocap_quat[self._mocap[k]] = [np.cos(yaw / 2.0), 0.0, 0.0, np.sin(yaw / 2.0)]
        return positions
