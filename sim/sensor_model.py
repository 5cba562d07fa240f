"""Sensor models of the 2-D task: the paper's analytic sensor and calibrated twins of the MuJoCo presets.

A sensor model decides, per step and landmark, whether the landmark is measured,
where the measurement lands and which variance V the filter gets, and how the
robot's own navigation error evolves (docs/METHOD.md §4, §7). Everything is a
batched numpy function of the state and of draws made at reset, so the
gymnasium env and the batched ``VecEnv`` run the same code:

* :class:`PaperSensor` (``"paper"``): the paper's sensor. A landmark whose true
  centre is in the hard FoV is measured as y + v, v ~ N(0, σ² I); V = σ²; the
  robot knows its position.
* :class:`TwinSensor` (``"ideal"``, ``"realistic"``, ``"harsh"``): the 2-D twin of
  a MuJoCo fidelity preset. Its detection rule (probability of a detection as a
  function of where the true centre lies relative to the camera footprint, per
  landmark object), the image error of a detection, the V the MuJoCo chain
  reports for it, and the own-pose error process all come from a calibration
  against the renderer (:class:`TwinCalibration`, a committed JSON file written
  by ``python -m policies.experiments.twin_calibration``), not from hand-set
  numbers. The navigation error is the preset's Gauss–Markov process, advanced by
  the preset's flight time of each step; a measurement inherits the shift that
  back-projection at the estimated pose gives (:func:`perception.pose.ground_shift`).

Randomness: the episode's measurement noise of :func:`sim.dynamics.sample_episode`
(N(0, σ²) per step and landmark) is the image noise of every model (the twin
rescales it); :meth:`SensorModel.draw` adds the model's own draws after the
episode's, so the 2-D part of an episode is the same under every model.
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from perception.pose import PERFECT_POSE, POSE_COMPONENTS, PoseErrorConfig, ground_shift
from sim.config import SensorConfig
from sim.fov import body_frame, in_fov, sdf_square

TWIN_PRESETS = ("ideal", "realistic", "harsh")
"""MuJoCo presets with a calibrated 2-D twin (the ``paper`` preset's 2-D side is the paper's sensor itself)."""
SENSOR_MODELS = ("paper", *TWIN_PRESETS)
"""Names of the sensor models: the paper's analytic sensor and the twins of the MuJoCo presets."""
CALIBRATION_VERSION = 1
"""Schema version of a twin calibration file."""


@dataclass(frozen=True)
class Reading:
    """What a sensor model returns for one step (batched: leading dimensions ``...``).

    Attributes:
        measured: Which landmarks were measured, bool (..., n).
        z: Measured planar centres (..., n, 2), metres (only read where measured).
        variance: Per-axis V of each measurement (..., n), m²; None means σ².
        in_fov: Whether each landmark's true centre lies in the hard FoV of the
            true position, bool (..., n) (splits detections into inside and outside).

    """

    measured: np.ndarray
    z: np.ndarray
    variance: np.ndarray | None
    in_fov: np.ndarray


@dataclass(frozen=True)
class OwnPose:
    """The robot's navigation error process and how it turns into measurement errors.

    Attributes:
        error: Stationary statistics of the error (``PERFECT_POSE``: the robot knows its pose).
        rigid: Whether the camera is rigidly mounted (else a gimbal levels it).
        altitude: Camera height above the ground, metres.
        flight: Flight-time model ``(profile, step_duration s, max_speed m/s,
            max_acceleration m/s²)`` of :class:`sim.mujoco.flight.FlightConfig`: the
            error advances by each step's flight time.

    """

    error: PoseErrorConfig = PERFECT_POSE
    rigid: bool = False
    altitude: float = 6.0
    flight: tuple[str, float, float, float] = ("linear", 1.0, 1e3, 1e3)

    def __post_init__(self) -> None:
        # Read on every step of the batched env: computed once.
        object.__setattr__(self, "_enabled", self.error.enabled)

    @property
    def enabled(self) -> bool:
        """Whether the robot's position estimate differs from the truth."""
        return self._enabled

    def durations(self, distance: np.ndarray) -> np.ndarray:
        """Flight time of steps of ``distance`` metres (...,), seconds."""
        from sim.mujoco.flight import segment_durations

        return segment_durations(distance, flight_config(self.flight))


@functools.lru_cache(maxsize=32)
def flight_config(flight: tuple[str, float, float, float]):
    """The :class:`sim.mujoco.flight.FlightConfig` of an :attr:`OwnPose.flight` tuple (built once per tuple)."""
    from sim.mujoco.flight import FlightConfig

    profile, step, speed, accel = flight
    return FlightConfig(profile=profile, step_duration=step, max_speed=speed, max_acceleration=accel)


class SensorModel:
    """Interface of a 2-D sensor model (see the module docstring)."""

    name: str = "custom"
    pose: OwnPose = OwnPose()

    def draw(self, rng: np.random.Generator, horizon: int, n: int) -> dict[str, np.ndarray]:
        """The model's own random draws of one episode (after the episode's), by name."""
        out: dict[str, np.ndarray] = {}
        if self.pose.enabled:
            out["pose"] = rng.standard_normal((horizon + 1, POSE_COMPONENTS))
        return out

    def draw_shapes(self, horizon: int, n: int) -> dict[str, tuple[int, ...]]:
        """Shapes of :meth:`draw`'s arrays (the batched env allocates them once)."""
        return {"pose": (horizon + 1, POSE_COMPONENTS)} if self.pose.enabled else {}

    def sense(
        self,
        agent: np.ndarray,
        landmarks: np.ndarray,
        noise: np.ndarray,
        draws: dict[str, np.ndarray],
        pose_error: np.ndarray,
        slots: np.ndarray,
    ) -> Reading:
        """Measure from the true positions ``agent`` (..., 2).

        Args:
            agent: True robot positions (..., 2).
            landmarks: True landmarks (..., n, 2).
            noise: The episode's N(0, σ²) measurement noise of this step (..., n, 2), metres.
            draws: This step's slice of :meth:`draw`'s arrays (leading dimensions ``...``).
            pose_error: Current navigation errors (..., 6).
            slots: Landmark slot indices (n,) (which library object each shows).

        """
        raise NotImplementedError


class PaperSensor(SensorModel):
    """The paper's 2-D sensor: centre in the hard FoV → measured as y + v, V = σ²."""

    name = "paper"

    def __init__(self, sensor: SensorConfig) -> None:
        self.sensor = sensor

    def sense(self, agent, landmarks, noise, draws, pose_error, slots) -> Reading:
        inside = in_fov(agent, landmarks, self.sensor)
        return Reading(inside, landmarks + noise, None, inside)


@dataclass(frozen=True)
class TwinCalibration:
    """The fit of a twin against the MuJoCo chain of one preset (see :func:`load_calibration`).

    Attributes:
        preset: The MuJoCo fidelity preset.
        edges: Bin edges of the signed distance of a landmark's true centre to the
            true camera footprint (negative inside), metres, increasing (B + 1,).
        objects: Library object names in slot order (slot j shows ``objects[j % K]``).
        detect: Probability of a detection per object and bin (K, B).
        error_var: Per-axis variance of a detection's image error (centre minus
            truth minus the pose shift) per object and bin, m² (K, B).
        image_var: The image part of V the chain reports, per object and bin, m²
            (K, B): the inverse of the mean reported information 1/V, so the twin
            adds the information the chain's detections add on average.
        pose_variance: The pose part of V the chain adds to every detection, m².
        footprint_half_side: Half-side of the camera footprint, metres.
        pose: The navigation error process.
        scene: What the calibration was made in (camera, objects, preset fingerprint).
        source: How it was made (command, seed, commit, sample counts).

    """

    preset: str
    edges: np.ndarray
    objects: tuple[str, ...]
    detect: np.ndarray
    error_var: np.ndarray
    image_var: np.ndarray
    pose_variance: float
    footprint_half_side: float
    pose: OwnPose
    scene: dict[str, Any] = field(default_factory=dict)
    source: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        k, b = len(self.objects), len(self.edges) - 1
        if b < 1 or np.any(np.diff(self.edges) <= 0):
            raise ValueError(f"twin calibration {self.preset!r}: edges must increase, got {self.edges.tolist()}")
        for name in ("detect", "error_var", "image_var"):
            arr = getattr(self, name)
            if arr.shape != (k, b) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise ValueError(
                    f"twin calibration {self.preset!r}: {name} must be finite, >= 0 and of shape ({k}, {b}), "
                    f"got shape {arr.shape}"
                )
        if np.any(self.detect > 1):
            raise ValueError(f"twin calibration {self.preset!r}: detection probabilities must lie in [0, 1]")
        if np.any(self.image_var <= 0):
            raise ValueError(f"twin calibration {self.preset!r}: image_var must be > 0")

    def to_json(self) -> dict[str, Any]:
        """The calibration as the JSON document :func:`load_calibration` reads."""
        return {
            "version": CALIBRATION_VERSION,
            "preset": self.preset,
            "edges": self.edges.tolist(),
            "objects": list(self.objects),
            "detect": self.detect.tolist(),
            "error_var": self.error_var.tolist(),
            "image_var": self.image_var.tolist(),
            "pose_variance": self.pose_variance,
            "footprint_half_side": self.footprint_half_side,
            "pose": {
                "error": {k: getattr(self.pose.error, k) for k in PoseErrorConfig.__dataclass_fields__},
                "rigid": self.pose.rigid,
                "altitude": self.pose.altitude,
                "flight": list(self.pose.flight),
            },
            "scene": self.scene,
            "source": self.source,
        }

    @classmethod
    def from_json(cls, doc: dict[str, Any], where: str) -> TwinCalibration:
        """Parse a calibration document; ``where`` names it in errors.

        Raises:
            ValueError: Naming the file and what is missing or malformed.

        """
        try:
            if doc.get("version") != CALIBRATION_VERSION:
                raise ValueError(f"version {doc.get('version')!r}, expected {CALIBRATION_VERSION}")
            p = doc["pose"]
            flight = p["flight"]
            pose = OwnPose(
                PoseErrorConfig(**p["error"]),
                bool(p["rigid"]),
                float(p["altitude"]),
                (str(flight[0]), float(flight[1]), float(flight[2]), float(flight[3])),
            )
            return cls(
                preset=str(doc["preset"]),
                edges=np.asarray(doc["edges"], dtype=float),
                objects=tuple(str(o) for o in doc["objects"]),
                detect=np.asarray(doc["detect"], dtype=float),
                error_var=np.asarray(doc["error_var"], dtype=float),
                image_var=np.asarray(doc["image_var"], dtype=float),
                pose_variance=float(doc["pose_variance"]),
                footprint_half_side=float(doc["footprint_half_side"]),
                pose=pose,
                scene=dict(doc.get("scene", {})),
                source=dict(doc.get("source", {})),
            )
        except (KeyError, TypeError, IndexError, ValueError) as exc:
            raise ValueError(f"{where}: not a twin calibration ({type(exc).__name__}: {exc})") from None


def calibration_path(preset: str) -> Path:
    """Where the committed calibration of ``preset`` lives (``assets/twin/<preset>.json``)."""
    from sim.mujoco.assets import TWIN_DIR

    return TWIN_DIR / f"{preset}.json"


def load_calibration(source: str | Path) -> TwinCalibration:
    """A twin calibration: a preset name (the committed file) or the path of a JSON file.

    Raises:
        ValueError: For an unknown preset, a preset without a committed
            calibration, or a file that is missing or not a calibration.

    """
    if isinstance(source, str) and source in SENSOR_MODELS:
        path = calibration_path(source)
        if not path.is_file():
            raise ValueError(
                f"no twin calibration for {source!r} at {path}; make it with "
                f"`python -m policies.experiments.twin_calibration --fidelity {source}`"
            )
    else:
        path = Path(source)
        if not path.is_file():
            raise ValueError(
                f"twin calibration {str(source)!r} is neither a sensor model {list(SENSOR_MODELS)} nor a file"
            )
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: cannot read a twin calibration ({exc})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: not a twin calibration (a JSON object expected)")
    return TwinCalibration.from_json(doc, str(path))


def fingerprint(value: object) -> str:
    """A short, stable hash of a settings object's ``repr`` (to check a calibration matches its preset)."""
    return hashlib.sha256(repr(value).encode()).hexdigest()[:16]


class TwinSensor(SensorModel):
    """The calibrated 2-D twin of a MuJoCo preset (see the module docstring).

    Args:
        calibration: The fit (:func:`load_calibration`).
        sensor: The task's sensor (its σ scales the episode's measurement noise;
            its FoV must be the calibration's camera footprint).

    Raises:
        ValueError: If the task's FoV is not the calibration's footprint.

    """

    def __init__(self, calibration: TwinCalibration, sensor: SensorConfig) -> None:
        half = calibration.footprint_half_side
        if sensor.fov_shape != "square" or not np.isclose(sensor.fov_size, half):
            raise ValueError(
                f"the {calibration.preset!r} twin sees the camera footprint, a square of half-side {half} m; "
                f"the task's FoV is {sensor.fov_shape} of size {sensor.fov_size} (use fov_shape='square', "
                f"fov_size={half})"
            )
        self.calibration = calibration
        self.sensor = sensor
        self.name = calibration.preset
        self.pose = calibration.pose
        self._error_std = np.sqrt(calibration.error_var) / sensor.sigma
        self._variance = calibration.image_var + calibration.pose_variance

    def draw(self, rng: np.random.Generator, horizon: int, n: int) -> dict[str, np.ndarray]:
        out = super().draw(rng, horizon, n)
        out["detect"] = rng.random((horizon, n))
        return out

    def draw_shapes(self, horizon: int, n: int) -> dict[str, tuple[int, ...]]:
        return {**super().draw_shapes(horizon, n), "detect": (horizon, n)}

    def sense(self, agent, landmarks, noise, draws, pose_error, slots) -> Reading:
        cal = self.calibration
        offset = body_frame(agent, landmarks)
        d = sdf_square(offset, cal.footprint_half_side)
        b = np.clip(np.searchsorted(cal.edges, d, side="right") - 1, 0, len(cal.edges) - 2)
        obj = np.broadcast_to(np.asarray(slots) % len(cal.objects), b.shape)
        # Beyond the last edge nothing is seen, whatever the last bin's rate.
        p = np.where(d < cal.edges[-1], cal.detect[obj, b], 0.0)
        measured = draws["detect"] < p
        z = landmarks + noise * self._error_std[obj, b][..., None]
        if self.pose.enabled:
            z = z + ground_shift(offset, self.pose.altitude, pose_error, self.pose.rigid)
        return Reading(measured, z, self._variance[obj, b], d <= 0.0)


def make_sensor_model(model: str | SensorModel | None, sensor: SensorConfig) -> SensorModel:
    """A sensor model from its name (``"paper"``, a twin preset, or a calibration file's path) or as given.

    Raises:
        ValueError: For an unknown name, a missing calibration, or a task FoV the twin cannot see with.

    """
    if model is None or model == "paper":
        return PaperSensor(sensor)
    if isinstance(model, SensorModel):
        return model
    if isinstance(model, str | Path):
        return TwinSensor(load_calibration(model), sensor)
    raise ValueError(f"sensor_model must be one of {list(SENSOR_MODELS)}, a calibration file, got {model!r}")
