"""The MuJoCo environment's sensor: the downward camera's images turned into measurements.

:class:`RenderedSensor` holds what rendering needs (the renderer, the camera, the
geom labels) and nothing about the episode; :class:`SensorChain` adds the stages of
a :class:`~sim.mujoco.fidelity.FidelityConfig` (every preset, ``ideal`` included,
runs this one chain): :meth:`SensorChain.measure` renders the current ``MjData``,
perceives at the drone's estimated pose and returns a :class:`SensorReading`. The
environment flies the quadrotor first and then asks the sensor, so other sensors
(other cameras, learned detectors) can be composed in its place. The sensing model
is described in ``docs/METHOD.md`` §7.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from perception.association import BiasTracker, LandmarkPrediction, Lookalikes, Silhouettes
from perception.camera import CameraPose, intrinsics_from_fovy
from perception.detection import BACKGROUND, Detection
from perception.rgb_detector import expected_chromaticity
from sim.mujoco import assets
from sim.mujoco.config import CameraConfig
from sim.mujoco.render import OffscreenRenderer, camera_id, groups_option
from sim.mujoco.scene import geom_vertices_in_body
from sim.mujoco.silhouettes import landmark_silhouettes


def view_inside_square(position: np.ndarray, xmat: np.ndarray, half_tan_x: float, half_tan_y: float,
                       reach: float) -> bool:  # fmt: skip
    """Whether every ground point a camera sees lies within [−reach, reach]² of the plane z = 0.

    The view's ground footprint is the convex quadrilateral of its four corner
    rays' ground points, so it lies in the square if they do.

    Args:
        position: The camera's world position (3,), metres.
        xmat: Its orientation (9,) row-major; columns x (right), y (up), z (backwards), OpenGL axes.
        half_tan_x: Tangent of half the horizontal field of view.
        half_tan_y: Tangent of half the vertical field of view.
        reach: Half-side of the square, metres.

    """
    px, py, pz = np.asarray(position).tolist()
    # Rows of the rotation, unrolled: this runs every step.
    m0, m1, m2, m3, m4, m5, m6, m7, m8 = np.asarray(xmat).ravel().tolist()
    if pz <= 0:
        return False
    for sx in (-half_tan_x, half_tan_x):
        for sy in (-half_tan_y, half_tan_y):
            dz = m6 * sx + m7 * sy - m8
            if dz >= 0:
                return False
            s = pz / dz
            if abs(px - (m0 * sx + m1 * sy - m2) * s) > reach or abs(py - (m3 * sx + m4 * sy - m5) * s) > reach:
                return False
    return True


class DeferredDepth:
    """The metric depth of a kept z-buffer, computed when first asked for (:attr:`SensorReading.depth`)."""

    def __init__(self, renderer: OffscreenRenderer, zbuffer: np.ndarray) -> None:
        """Keep ``zbuffer`` (H, W) float32 (a copy the caller owns) and the renderer that converts it."""
        self._renderer, self._zbuffer = renderer, zbuffer

    def __call__(self) -> np.ndarray:
        """The depth (H, W) float32, metres: :meth:`OffscreenRenderer.linear_depth` of the z-buffer."""
        return self._renderer.linear_depth(self._zbuffer)


@dataclass(frozen=True)
class SensorReading:
    """One measurement of the downward camera.

    Attributes:
        detection: Per-landmark detection (centres, pixel counts, flags).
        depth: The depth image measured from, metres (noise included), (H, W)
            (given as a :class:`DeferredDepth` where nothing read it: computed when first asked for).
        labels: Landmark id per pixel, −1 for the background, (H, W).
        variance: Per-axis variance of each centre, m², (n,): the V of the filter.
        image_variance: Its image part alone (without the pose biases), m², (n,).
        false_association: Detections whose pixels are mostly not their landmark's
            in the true segmentation (a wrong association of the RGB detector, or
            a boundary error that swapped a mask), bool (n,); evaluation only.

    """

    detection: Detection
    _depth: np.ndarray | DeferredDepth
    labels: np.ndarray
    variance: np.ndarray
    image_variance: np.ndarray
    false_association: np.ndarray

    @property
    def depth(self) -> np.ndarray:
        """The depth image measured from, metres (H, W) float32."""
        depth = self._depth
        if isinstance(depth, DeferredDepth):
            depth = depth()
            object.__setattr__(self, "_depth", depth)  # computed once; the reading stays as it was given
        return depth


class RenderedSensor:
    """The quadrotor's downward camera: true depth, labels and RGB of the current state.

    The renderer is shared (the environment renders its chase view with it) and
    belongs to the caller, who closes it.
    """

    def __init__(self, renderer: OffscreenRenderer, camera: CameraConfig, n_landmarks: int) -> None:
        """Look up the camera and the landmark geoms in the renderer's model.

        Args:
            renderer: Renderer of the scene's model.
            camera: The downward camera's settings (resolution, altitude, FoV).
            n_landmarks: Landmarks in the scene (geoms ``landmark_<j>_visual``).

        Raises:
            ValueError: If the model lacks the downward camera or a landmark geom.

        """
        self.renderer = renderer
        self.camera = camera
        self.n_landmarks = n_landmarks
        model = renderer.model
        self.camera_id = camera_id(model, assets.DOWN_CAMERA)
        self.option = groups_option(assets.DOWN_CAMERA_GROUPS)
        self.geom_labels = np.full(model.ngeom, BACKGROUND, dtype=np.int32)
        for j in range(n_landmarks):
            gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, assets.landmark_geom(j))
            if gid < 0:
                raise ValueError(f"model has no landmark geom {assets.landmark_geom(j)!r}")
            self.geom_labels[gid] = j
        res = camera.resolution
        self.intrinsics = intrinsics_from_fovy(camera.fovy_deg, res, res)
        self._init_sensor_floor(model)

    def _init_sensor_floor(self, model: mujoco.MjModel) -> None:
        """The depth pass's option with the sensor floor in place of the ground, and where it may be used.

        The sensor floor (:func:`sim.mujoco.scene.add_sensor_floor`) is drawn with
        the ground's own grid quads, except in its outermost cells; so the pass
        draws it instead of the ground while the camera's ground footprint lies
        a whole cell inside its edge (:meth:`sees_sensor_floor_only`).
        """
        geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, assets.SENSOR_FLOOR_GEOM)
        self.floor_option: mujoco.MjvOption | None = None
        self.floor_reach = 0.0
        if geom >= 0:
            groups = [assets.GROUP_SENSOR_FLOOR if g == assets.GROUP_WORLD else g for g in assets.DOWN_CAMERA_GROUPS]
            self.floor_option = groups_option(groups)
            half, cell = float(model.geom_size[geom][0]), float(model.geom_size[geom][2])
            self.floor_reach = half - 2.0 * cell
        # Half the view's tangent (the viewport is square: the same across and along).
        self._half_tan = math.tan(math.radians(float(model.cam_fovy[self.camera_id])) / 2.0)

    def sees_sensor_floor_only(self, data: mujoco.MjData) -> bool:
        """Whether every ground point the camera sees now lies within the sensor floor's inner cells."""
        if self.floor_option is None:
            return False
        t = self._half_tan
        return view_inside_square(data.cam_xpos[self.camera_id], data.cam_xmat[self.camera_id], t, t, self.floor_reach)

    def images(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Render now: ``(true depth (H, W) metres, labels (H, W))``."""
        res = self.camera.resolution
        option = self.floor_option if self.sees_sensor_floor_only(data) else self.option
        return self.renderer.depth_and_segmentation(data, self.camera_id, res, res, option, self.geom_labels)

    def rgb(self, data: mujoco.MjData) -> np.ndarray:
        """The downward camera's RGB image now, (H, W, 3) uint8."""
        res = self.camera.resolution
        return self.renderer.rgb(data, self.camera_id, res, res, self.option)

    def pose(self, data: mujoco.MjData) -> CameraPose:
        """The downward camera's pose in ``data``."""
        return CameraPose.from_opengl(data.cam_xpos[self.camera_id], data.cam_xmat[self.camera_id])


def false_associations(detected: np.ndarray, seen: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Which detections are mostly made of pixels that truly belong elsewhere, bool (n,).

    Args:
        detected: Which landmarks were detected, bool (n,).
        seen: The landmark id per pixel that perception used (H, W), −1 background.
        truth: The true landmark id per pixel (H, W), −1 background.

    """
    n = len(detected)
    wrong = np.zeros(n, dtype=bool)
    ids = np.flatnonzero(detected)
    if len(ids) == 0:
        return wrong
    # One count of (seen id, true id + 1) pairs over the landmark pixels; slot 0 of a row: background.
    fg = seen != BACKGROUND
    pairs = np.bincount(seen[fg] * (n + 1) + (truth[fg] + 1), minlength=n * (n + 1)).reshape(n, n + 1)
    wrong[ids] = pairs[ids].argmax(axis=1) != ids + 1
    return wrong


def footprint_reach(model: mujoco.MjModel, geom: int, headings: int = 72) -> tuple[float, float]:
    """Mean and variance over headings of a mesh geom's planar extent from its body origin, metres, m².

    The extent in direction u is max over the mesh's vertices of (v · u), the
    vertices taken in the body frame (MuJoCo stores a mesh recentred at its own
    frame, placed by ``geom_pos`` / ``geom_quat``). A landmark's heading is
    unknown to the drone, so a truncated landmark's centre uses the mean and its
    V the spread (docs/METHOD.md §7).
    """
    body = geom_vertices_in_body(model, geom)
    angles = np.linspace(0.0, 2.0 * np.pi, headings, endpoint=False)
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    extent = (body[:, :2] @ dirs.T).max(axis=0)
    return float(extent.mean()), float(extent.var())


def landmark_colours(model: mujoco.MjModel, n_landmarks: int) -> np.ndarray:
    """Each landmark geom's material colour (n, 4), RGBA in [0, 1]: a texture's mean colour times its material's."""
    return geom_colours(model, [assets.landmark_geom(j) for j in range(n_landmarks)])


def geom_colours(model: mujoco.MjModel, names: list[str]) -> np.ndarray:
    """The material colour (k, 4) of the geoms ``names``, RGBA in [0, 1]: a texture's mean times its material's."""
    rgba = []
    role = int(mujoco.mjtTextureRole.mjTEXROLE_RGB)
    for name in names:
        geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        mat = int(model.geom_matid[geom])
        colour = np.array(model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[geom], dtype=float)
        tex = int(model.mat_texid[mat, role]) if mat >= 0 else -1
        if tex >= 0:  # a textured object looks like its image's mean colour
            start, size = int(model.tex_adr[tex]), int(model.tex_height[tex] * model.tex_width[tex])
            channels = int(model.tex_nchannel[tex])
            pixels = np.asarray(model.tex_data[start : start + size * channels], dtype=float).reshape(size, channels)
            colour[:3] *= pixels[:, :3].mean(axis=0) / 255.0
        rgba.append(colour)
    return np.array(rgba, dtype=float).reshape(-1, 4)


class LandmarkTracking:
    """What the RGB detector is told of the landmarks in one episode: the bias tracker and their colours.

    The detector's own state (docs/METHOD.md §7, "Association without ids"): a
    :class:`~perception.association.BiasTracker` started from the episode's prior,
    advanced by each step's flight time, fed with each step's detections, and the
    chromaticity each landmark's object is expected to show. Both MuJoCo
    environments hold one per episode where the preset uses the RGB detector.

    Args:
        fidelity: The preset (its pose error gives the bias's σ and τ, its detector the colour model).
        colours: Each landmark's material colour (n, 4) (:attr:`SensorChain.colours`).
        prior_mean: The landmarks' prior positions (n, 2), metres.
        prior_var: Their prior variance per axis, m² (how μ₀ is drawn).
        altitude: Camera height, metres (the pose error's tilt part of a ground point).
        distractor_colours: The material colour (k, 4) of each distractor the scene
            declares (:func:`geom_colours`; None or none: no distractors).
        distractor_area: The area the distractors stand in, m² (their density is
            one per this area each).
        silhouettes: The most pixels each landmark's object fills
            (:attr:`SensorChain.silhouettes`; None: the detector is not told their
            sizes, as on a height field, where an object on a rise looks larger).

    """

    def __init__(self, fidelity, colours: np.ndarray, prior_mean: np.ndarray, prior_var: float,
                 altitude: float, distractor_colours: np.ndarray | None = None,
                 distractor_area: float = 1.0, silhouettes: Silhouettes | None = None) -> None:  # fmt: skip
        pose = fidelity.pose
        self.tracker = BiasTracker(prior_mean, prior_var, pose.horizontal_std, pose.position_tau)
        self.chroma = expected_chromaticity(colours, fidelity.detector)
        self.silhouettes = silhouettes
        self.lookalikes: Lookalikes | None = None
        """The declared distractors as the association's clutter of known colours (None: none declared)."""
        if distractor_colours is not None and len(distractor_colours):
            if not (math.isfinite(distractor_area) and distractor_area > 0):
                raise ValueError(f"the distractors' area must be a finite number > 0 m², got {distractor_area!r}")
            k = len(distractor_colours)
            self.lookalikes = Lookalikes(np.full(k, 1.0 / distractor_area),
                                         expected_chromaticity(distractor_colours, fidelity.detector))  # fmt: skip
        # The bias state is the horizontal position error; the rest of the pose error adds to w.
        self.extra_variance = max(fidelity.pose_variance(altitude) - pose.horizontal_std**2, 0.0)

    def prediction(self, duration: float) -> LandmarkPrediction:
        """Advance the bias by the step's flight time (s); where the landmarks should appear, and their colours."""
        self.tracker.predict(duration)
        return self.tracker.prediction()._replace(chroma=self.chroma, lookalikes=self.lookalikes,
                                                  silhouettes=self.silhouettes)  # fmt: skip

    def fuse(self, det: Detection, image_variance: np.ndarray) -> None:
        """Feed the tracker the step's detections with their image V (m² per axis)."""
        ids = np.flatnonzero(det.detected)
        self.tracker.update(ids, det.centres[ids], image_variance[ids] + self.extra_variance)


class SensorChain(RenderedSensor):
    """The full sensor chain of a :class:`~sim.mujoco.fidelity.FidelityConfig` (docs/METHOD.md §7).

    Renders the true depth and labels (and RGB for the RGB detector) from
    wherever the flight model put the camera, then runs
    :func:`~sim.mujoco.fidelity.perceive` at the drone's *estimated* pose:
    depth noise and dropout, boundary errors or the RGB detector with
    association (no ground-truth ids), back-projection, and the centre of
    landmarks cut by the border from their known footprint. V is the preset's
    calibrated image part plus the analytic pose part; the reading carries the
    image part alone (``image_variance``) for the evaluation posterior, which
    models the pose part as a bias (:mod:`sim.mujoco.consistency`).
    """

    def __init__(
        self,
        renderer: OffscreenRenderer,
        camera: CameraConfig,
        fidelity,
        n_landmarks: int,
        calibrations: list[str | None] | None = None,
    ) -> None:
        """Look up the camera and landmark geoms; measure each landmark object's footprint reach.

        ``calibrations``: the library object each landmark's calibration terms are looked up
        by (:attr:`sim.mujoco.catalog.CatalogEntry.calibration`; None: the preset's defaults).
        """
        super().__init__(renderer, camera, n_landmarks)
        self.fidelity = fidelity
        names = list(calibrations) if calibrations is not None else [None] * n_landmarks
        if len(names) != n_landmarks:
            raise ValueError(f"calibrations must name one object per landmark ({n_landmarks}), got {len(names)}")
        self.truncated_variance = np.array([fidelity.truncated_variance_of(name) for name in names])
        """Each landmark's truncation term, m² (its object's, :meth:`FidelityConfig.truncated_variance_of`)."""
        model = renderer.model
        reach = [footprint_reach(model, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, assets.landmark_geom(j)))
                 for j in range(n_landmarks)]  # fmt: skip
        self.reach = np.array([r[0] for r in reach])
        self.reach_var = np.array([r[1] for r in reach])
        self.colours = landmark_colours(model, n_landmarks)
        """Each landmark's material colour (n, 4), what the RGB detector expects it to look like."""
        self.silhouettes: Silhouettes | None = None
        """The most pixels each landmark's object fills: the RGB detector's size model (None for true labels)."""
        if fidelity.segmentation == "rgb_detector":
            self.silhouettes = landmark_silhouettes(model, n_landmarks, camera)
        self._constants_key: tuple | None = None
        self._constants_value = (0.0, 0.0)
        self._empty_variance: tuple | None = None

    def measure(
        self,
        data: mujoco.MjData,
        pose_error,
        commanded_rotation: np.ndarray | None,
        prediction: LandmarkPrediction,
        rng: np.random.Generator,
    ) -> SensorReading:
        """Render and perceive one frame (see the class docstring); ``prediction``: where the landmarks are expected."""
        cfg = self.fidelity
        if cfg.segmentation == "ground_truth":
            labels, zbuffer = self._labels_and_zbuffer(data)
            if not (labels != BACKGROUND).any():
                return self._nothing_seen(labels, zbuffer, len(prediction.mean))
            depth = self.renderer.linear_depth(zbuffer)
        else:
            depth, labels = self.images(data)
        from sim.mujoco.fidelity import SensorFrame, perceive

        rgb = self.rgb(data) if cfg.segmentation == "rgb_detector" else None
        frame = SensorFrame(depth, labels, rgb, self.pose(data), commanded_rotation, self.intrinsics)
        det, noisy, seen = perceive(frame, pose_error, prediction, cfg, rng, reach=self.reach)
        white = cfg.variance_scale * self.image_variance(det)
        wrong = false_associations(det.detected, seen, labels)
        return SensorReading(det, noisy, seen, white + self._constants()[0], white, wrong)

    def _labels_and_zbuffer(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`images` with the depth left as the renderer's z-buffer (a view, valid until the next render)."""
        res = self.camera.resolution
        option = self.floor_option if self.sees_sensor_floor_only(data) else self.option
        return self.renderer.segmentation_and_zbuffer(data, self.camera_id, res, res, option, self.geom_labels)

    def _nothing_seen(self, labels: np.ndarray, zbuffer: np.ndarray, n: int) -> SensorReading:
        """The reading of true labels without a landmark pixel: what :func:`~sim.mujoco.fidelity.perceive` gives.

        Perception would return the true depth and labels and detect nothing
        (its shortcut for such frames), so the reading holds the labels, the
        depth deferred (a copy of the z-buffer: most steps see no landmark and
        nothing reads their depth) and the V of no detection, which depends on
        the settings alone and is computed once.
        """
        from sim.mujoco.fidelity import nothing_detected

        det = nothing_detected(n)
        key = (self.fidelity, self.camera, n)
        cached = self._empty_variance
        if cached is None or any(a is not b for a, b in zip(cached[0], key, strict=True)):
            white = self.fidelity.variance_scale * self.image_variance(det)
            cached = self._empty_variance = (key, white, white + self._constants()[0])
        _, white, variance = cached
        depth = DeferredDepth(self.renderer, zbuffer.copy())
        return SensorReading(det, depth, labels, variance.copy(), white.copy(), np.zeros(n, dtype=bool))

    def _constants(self) -> tuple[float, float]:
        """The pose part of V (m²) and the depth σ at the ground (m) of the current preset and camera.

        They depend on the settings alone, so they are computed again only when
        :attr:`fidelity` or :attr:`camera` is replaced.
        """
        key = (self.fidelity, self.camera)
        if self._constants_key is None or any(a is not b for a, b in zip(self._constants_key, key, strict=True)):
            cfg, alt = self.fidelity, self.camera.altitude
            self._constants_value = (cfg.pose_variance(alt), cfg.depth_std(alt, self.intrinsics.fx))
            self._constants_key = key
        return self._constants_value

    def image_variance(self, det) -> np.ndarray:
        """Per-axis V of the image part of each detection, m²: calibrated fit, plus the truncation terms."""
        cfg = self.fidelity
        var = np.asarray(cfg.measurement.variance(det.pixels, self._constants()[1]), dtype=float)
        if cfg.use_truncated:
            var = var + det.truncated * (self.reach_var + self.truncated_variance)
        return var
