"""The joint exploration task's core (paper Sec. III-D): configuration, episodes and the pure step.

A point robot flies over a 30 × 30 m area of unit tiles for 15 steps. Landmarks follow
the landmark task exactly (:func:`sim.information.filter_update`); the map follows
:mod:`sim.exploration`. The reward is ρ α_land r_land + (1 − ρ) α_map r_map. The step is
one pure function over leading batch dimensions: :func:`joint_update` from one step's
readings, and :func:`joint_step`, the move and a sensor's readings
(:class:`ExplorationReading`) before it. The gymnasium environment and the batched
``ExplorationVecEnv`` (:mod:`sim.exploration_env`) are adapters over it and over one
sensor object (:class:`AnalyticExplorationSensor` by default), and give the same
trajectories for the same seeds; the rendered environment (``sim.mujoco.exploration_env``)
is the gymnasium one with a rendered sensor's readings. Method: docs/METHOD.md §8; choices (layouts, normalizers,
observation scaling): docs/EXPLORATION.md.

Why one module: the configuration, the episode draws, the sensor and the step are the
task's one definition, which the 2-D, batched and rendered environments all adapt; the
map math it calls lives in :mod:`sim.exploration`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from gymnasium import spaces

from sim import observation as obs_layout
from sim.config import (
    SensorConfig,
    build_config,
    check_fraction,
    check_positive,
    check_positive_int,
    config_keywords,
)
from sim.dynamics import as_numbers, as_points, move
from sim.exploration import (
    MapConfig,
    coverage,
    estimate_occupancy,
    map_error,
    map_image,
    map_information_update,
    map_kalman_update,
    map_log_det_gain,
    rasterize,
    sample_obstacles,
    tile_visibility,
    tiles_in_fov,
    validate_obstacles,
)
from sim.fov import in_fov
from sim.information import filter_update

ALPHA_LAND = 1.0
"""Normalizer of the landmark term: 1, so r_land keeps the landmark task's scale (reward ~ 30)."""

ALPHA_MAP = 0.027
"""Normalizer of the map term: E[R_land] / E[R_map] of the random policy on the training
distribution (episode sums, measured by :func:`sim.exploration_env.calibrate_normalizers` with 2000 episodes,
seed 0; see docs/EXPLORATION.md), so both terms have the same mean under a random policy."""

TEST_LANDMARK_AREA: tuple[float, float] = (20.0, 25.0)
"""Landmark area of the test layouts (paper IV-D), metres: far from the start area."""

RESET_OPTIONS = ("agent", "landmarks", "obstacles")
"""Keys ``reset(options=...)`` accepts to fix parts of an episode."""


@dataclass(frozen=True)
class ExplorationConfig:
    """The joint task (paper Sec. IV-D; docs/METHOD.md §8).

    Attributes:
        rho: Weight ρ ∈ [0, 1] of the landmark term (0.2 exploration-exploitation,
            1.0 exploitation).
        n_landmarks: Number of landmarks.
        horizon: Steps per episode.
        landmark_area: Landmarks are drawn uniform in [lo, hi]², metres.
        cluster_prob: Probability that an episode's landmarks are drawn uniform in
            one square of side ``cluster_size`` instead (its lower-left corner uniform
            among the squares inside ``landmark_area``); 0 is the paper's distribution.
            A training option: the test layouts cluster the landmarks far from the
            start (docs/EXPLORATION.md, *Training*).
        cluster_size: Side of that square, metres.
        agent_area: The agent starts uniform in [lo, hi]², metres.
        action_scale: Metres per step per unit action (u = 3 a).
        init_info: Initial landmark information per axis, 1/m².
        alpha_land: Normalizer α_land of r_land.
        alpha_map: Normalizer α_map of r_map.
        sensor: Sensor and FoV, shared by landmarks and tiles.
        map: The tiled map.
        time_input: The observation also carries ``"time"``, the share of the episode
            left, (H − t) / H (off: the paper's two keys). The landmark state and the
            map only imply how many steps are left, and a finite-horizon policy's best
            action depends on it.

    """

    rho: float = 0.2
    n_landmarks: int = 5
    horizon: int = 15
    landmark_area: tuple[float, float] = (5.0, 25.0)
    cluster_prob: float = 0.0
    cluster_size: float = 5.0
    agent_area: tuple[float, float] = (13.0, 17.0)
    action_scale: float = 3.0
    init_info: float = 0.5
    alpha_land: float = ALPHA_LAND
    alpha_map: float = ALPHA_MAP
    sensor: SensorConfig = field(default_factory=SensorConfig)
    map: MapConfig = field(default_factory=MapConfig)
    time_input: bool = False

    def __post_init__(self) -> None:
        check_fraction("rho", self.rho)
        check_positive_int("n_landmarks", self.n_landmarks)
        check_positive_int("horizon", self.horizon)
        check_positive("action_scale", self.action_scale)
        check_positive("init_info", self.init_info)
        check_positive("alpha_land", self.alpha_land)
        check_positive("alpha_map", self.alpha_map)
        check_fraction("cluster_prob", self.cluster_prob)
        check_positive("cluster_size", self.cluster_size)
        for name in ("landmark_area", "agent_area"):
            lo, hi = getattr(self, name)
            if not (0.0 <= lo < hi <= self.map.size):
                raise ValueError(f"{name} must be (lo, hi) with 0 <= lo < hi <= {self.map.size}, got {(lo, hi)}")
        width = self.landmark_area[1] - self.landmark_area[0]
        if self.cluster_size > width:
            raise ValueError(
                f"cluster_size must be at most the landmark area's width {width:g} m, got {self.cluster_size:g}"
            )

    @property
    def position_range(self) -> tuple[float, float]:
        """Finite bounds of every reachable coordinate (agent and estimates), metres."""
        reach = self.action_scale * self.horizon
        margin = max(10.0, 10.0 * self.sensor.sigma)
        lo = min(self.agent_area[0] - reach, self.landmark_area[0]) - margin
        hi = max(self.agent_area[1] + reach, self.landmark_area[1]) + margin
        return lo, hi

    @property
    def landmark_info_limit(self) -> float:
        """Largest landmark information entry reachable in an episode, 1/m²."""
        return self.init_info + self.horizon * self.sensor.measurement_info


EXPLORATION_NESTED = {"sensor": SensorConfig, "map": MapConfig}
EXPLORATION_KEYWORDS: tuple[str, ...] = tuple(config_keywords(ExplorationConfig, EXPLORATION_NESTED))
"""The task keywords of ``JointExploration2D-v0``: the fields of :class:`ExplorationConfig`, of its
:class:`~sim.config.SensorConfig` and of its :class:`~sim.exploration.MapConfig` by name (the map's
``sigma`` as ``map_sigma``)."""


def make_config(**settings: Any) -> ExplorationConfig:
    """An :class:`ExplorationConfig` from the environment's task keywords (:data:`EXPLORATION_KEYWORDS`).

    Unset fields keep their dataclass defaults (the paper's task).

    Raises:
        TypeError: For a keyword that is no field, listing the valid ones.
        ValueError: For a setting out of range.

    """
    return build_config(ExplorationConfig, EXPLORATION_NESTED, settings, "JointExploration2D-v0")


def observation_space(config: ExplorationConfig) -> spaces.Dict:
    """``Dict(landmarks=[x, diag Y, μ] (2 + 4n), map=(ξ, Ȳ) flat (2 · H · W) in [0, 1])``."""
    n = config.n_landmarks
    lo, hi = config.position_range
    low = np.concatenate([np.full(2, lo), np.zeros(2 * n), np.full(2 * n, lo)]).astype(np.float32)
    high = np.concatenate([np.full(2, hi), np.full(2 * n, config.landmark_info_limit), np.full(2 * n, hi)])
    keys = {
        "landmarks": spaces.Box(low, high.astype(np.float32), dtype=np.float32),
        "map": spaces.Box(0.0, 1.0, shape=(2 * config.map.n_tiles,), dtype=np.float32),
    }
    if config.time_input:
        keys["time"] = spaces.Box(0.0, 1.0, shape=(1,), dtype=np.float32)
    return spaces.Dict(keys)


ACTION_SPACE = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


# -- episodes and the pure step ------------------------------------------------------------
@dataclass
class ExplorationEpisode:
    """Everything an episode needs, drawn at reset (noise already scaled)."""

    landmarks: np.ndarray
    """True landmarks (n, 2)."""
    agent: np.ndarray
    """Start (2,)."""
    obstacles: np.ndarray
    """Obstacle rectangles (K, 4) [x0, y0, x1, y1]."""
    occupancy: np.ndarray
    """True occupancy (n_m,), ±1."""
    mean: np.ndarray
    """Initial landmark estimates μ₀ ~ N(y, σ² I) (n, 2)."""
    meas_noise: np.ndarray
    """Landmark measurement noise (horizon, n, 2)."""
    map_noise: np.ndarray
    """Tile measurement noise (horizon, n_m)."""


def parse_reset_options(options: dict, config: ExplorationConfig, what: str = "options") -> dict[str, np.ndarray]:
    """Validate ``reset`` options ``{"landmarks": n×2, "agent": [x, y], "obstacles": K×4}``.

    Positions must be real numbers inside the map [0, size]²; exploration episode files
    go through this same check before a run (:func:`policies.experiments.exploration.load_layouts`).

    Args:
        options: Any subset of :data:`RESET_OPTIONS`.
        config: The task: n and the map.
        what: How messages name ``options`` (``"options['agent'] must ..."``).

    Raises:
        ValueError: For an unknown key, a non-number, a wrong shape or a position or obstacle outside the map.

    """
    if not isinstance(options, dict):
        raise ValueError(f"reset {what} must be a dict, got {type(options).__name__}")
    unknown = set(options) - set(RESET_OPTIONS)
    if unknown:
        raise ValueError(f"unknown reset {what} {sorted(unknown)}; allowed: {list(RESET_OPTIONS)}")
    fixed: dict[str, np.ndarray] = {}
    if "landmarks" in options:
        fixed["landmarks"] = _map_points(options["landmarks"], config.n_landmarks, f"{what}['landmarks']", config)
    if "agent" in options:
        name = f"{what}['agent']"
        agent = as_numbers(options["agent"], name)
        if agent.shape != (2,):
            raise ValueError(f"{name} must be [x, y], got shape {agent.shape}")
        fixed["agent"] = _map_points(agent[None], 1, name, config)[0]
    if "obstacles" in options:
        name = f"{what}['obstacles']"
        try:
            fixed["obstacles"] = validate_obstacles(as_numbers(options["obstacles"], name), config.map)
        except ValueError as exc:
            raise ValueError(f"{name}: {exc}") from None
    return fixed


def _map_points(value: object, n: int, what: str, config: ExplorationConfig) -> np.ndarray:
    """``value`` as n checked points inside the map [0, size]²."""
    points = as_points(value, n, what)
    size = config.map.size
    if np.any(points < 0.0) or np.any(points > size):
        raise ValueError(f"{what} must lie inside the map [0, {size:g}]² m, got {points.tolist()}")
    return points


def sample_episode(
    rng: np.random.Generator,
    config: ExplorationConfig,
    landmarks: np.ndarray | None = None,
    agent: np.ndarray | None = None,
    obstacles: np.ndarray | None = None,
) -> ExplorationEpisode:
    """Draw an episode, optionally fixing its landmarks, start or obstacle layout.

    The generator is always used in the same order (landmarks, agent, obstacles,
    estimate noise, landmark noise, tile noise); fixed parts only replace draws, so
    fixing a layout leaves the noise of the episode unchanged. With
    ``config.cluster_prob > 0`` two more draws follow (cluster or not, the square's
    corner) and a clustered episode maps the drawn landmarks into the square, so the
    stream of the paper's distribution (``cluster_prob = 0``) is untouched.
    """
    n, h, sigma = config.n_landmarks, config.horizon, config.sensor.sigma
    drawn_landmarks = rng.uniform(*config.landmark_area, size=(n, 2))
    drawn_agent = rng.uniform(*config.agent_area, size=2)
    drawn_obstacles = sample_obstacles(rng, config.map)
    est = rng.standard_normal((n, 2))
    meas = rng.standard_normal((h, n, 2))
    tiles = rng.standard_normal((h, config.map.n_tiles))
    if config.cluster_prob > 0.0:
        lo, hi = config.landmark_area
        clustered = rng.random() < config.cluster_prob
        corner = rng.uniform(lo, hi - config.cluster_size, size=2)
        if clustered:
            drawn_landmarks = corner + (drawn_landmarks - lo) * (config.cluster_size / (hi - lo))
    landmarks = drawn_landmarks if landmarks is None else np.array(landmarks, dtype=float)
    agent = drawn_agent if agent is None else np.array(agent, dtype=float)
    obstacles = drawn_obstacles if obstacles is None else np.array(obstacles, dtype=float).reshape(-1, 4)
    return ExplorationEpisode(
        landmarks=landmarks,
        agent=agent,
        obstacles=obstacles,
        occupancy=rasterize(obstacles, config.map),
        mean=landmarks + sigma * est,
        meas_noise=sigma * meas,
        map_noise=config.map.sigma * tiles,
    )


@dataclass
class JointState:
    """The belief of one or a batch of episodes (leading dimensions first)."""

    agent: np.ndarray
    """Agent positions (..., 2)."""
    mean: np.ndarray
    """Landmark estimates (..., n, 2)."""
    info: np.ndarray
    """Landmark information diagonals (..., n, 2)."""
    map_mean: np.ndarray
    """Tile estimates m̂ (..., n_m)."""
    map_kf_info: np.ndarray
    """Information of the tile estimates from real measurements (..., n_m)."""
    map_info: np.ndarray
    """Soft tile information Ȳ (..., n_m)."""
    xi: np.ndarray
    """Soft visibility ξ of the tiles from the current position (..., n_m)."""
    count: np.ndarray
    """Measurements of each tile so far (..., n_m)."""


def initial_state(agent: np.ndarray, mean: np.ndarray, config: ExplorationConfig, centres: np.ndarray) -> JointState:
    """The belief at reset: landmark information ``init_info``, tiles at Ȳ₀, nothing measured."""
    lead = agent.shape[:-1]
    n_m = config.map.n_tiles
    prior = config.map.prior_info
    return JointState(
        agent=np.array(agent, dtype=float),
        mean=np.array(mean, dtype=float),
        info=np.full((*lead, config.n_landmarks, 2), config.init_info),
        map_mean=np.zeros((*lead, n_m)),
        map_kf_info=np.full((*lead, n_m), prior),
        map_info=np.full((*lead, n_m), prior),
        xi=tile_visibility(agent, centres, config.sensor),
        count=np.zeros((*lead, n_m), dtype=np.int64),
    )


@dataclass
class JointStep:
    """One transition's outputs besides the new state."""

    r_land: np.ndarray
    """Landmark log-det gain (...)."""
    r_map: np.ndarray
    """Map log-det gain (...)."""
    measured: np.ndarray
    """Which landmarks were measured (..., n)."""


def joint_update(
    state: JointState,
    agent: np.ndarray,
    landmark_z: np.ndarray,
    landmark_measured: np.ndarray,
    tile_z: np.ndarray,
    tiles_read: np.ndarray,
    config: ExplorationConfig,
    centres: np.ndarray,
    landmark_var: float | np.ndarray | None = None,
) -> tuple[JointState, JointStep]:
    """Update both beliefs from one step's measurements at the new position ``agent``.

    The filters of docs/METHOD.md §8, whoever measured: landmark Kalman mean update
    with z (variance ``landmark_var``, default σ²) and the soft information update at
    the updated estimates; tile Kalman update with ``tile_z`` (already noisy) for the
    tiles read; every tile's Ȳ grows by ξ/σ² with ξ from ``agent``. The 2-D step
    (:func:`joint_step`) and the rendered one (``sim.mujoco.exploration_env``) both
    end here, so the two environments differ only in what their sensors return.
    """
    sensor = config.sensor
    belief = filter_update(agent, state.mean, state.info, landmark_z, landmark_measured, sensor, landmark_var)
    map_mean, map_kf_info = map_kalman_update(state.map_mean, state.map_kf_info, tile_z, tiles_read, config.map.sigma)
    xi = tile_visibility(agent, centres, sensor)
    map_info = map_information_update(state.map_info, xi, config.map.sigma)
    new = JointState(agent, belief.mean, belief.info, map_mean, map_kf_info, map_info, xi, state.count + tiles_read)
    return new, JointStep(belief.gains.sum(axis=-1), map_log_det_gain(state.map_info, map_info), landmark_measured)


@dataclass(frozen=True)
class ExplorationReading:
    """What the joint task's sensor returns for one step (batched: leading dimensions ``...``).

    Attributes:
        landmark_z: Measured planar landmark centres (..., n, 2), metres (read only where measured).
        landmark_measured: Which landmarks were measured, bool (..., n).
        tile_z: Measured occupancy of every tile (..., n_tiles), in the map's units (+1
            occupied, −1 free, plus noise; read only where read).
        tiles_read: Which tiles were read, bool (..., n_tiles).
        landmark_var: Per-axis variance V of each landmark measurement, m², broadcastable
            to (..., n, 1); None: the task's σ².

    """

    landmark_z: np.ndarray
    landmark_measured: np.ndarray
    tile_z: np.ndarray
    tiles_read: np.ndarray
    landmark_var: np.ndarray | None = None


class AnalyticExplorationSensor:
    """The joint task's analytic sensor (paper Sec. III-D): hard FoV, additive noise, the true position.

    Landmarks whose true centre lies in the hard FoV around the robot give z = y + v;
    tiles whose centre lies in it give z = m + v, with the episode's noise draws v. The
    single and the batched environment call the same object, so a sensor given to one
    is the sensor that the other (and so training) uses.

    Args:
        sensor: The FoV (:class:`~sim.config.SensorConfig`), usually the task's ``config.sensor``.

    """

    def __init__(self, sensor: SensorConfig) -> None:
        self.sensor = sensor

    def read(
        self,
        agent: np.ndarray,
        landmarks: np.ndarray,
        occupancy: np.ndarray,
        meas_noise: np.ndarray,
        map_noise: np.ndarray,
        centres: np.ndarray,
    ) -> ExplorationReading:
        """One step's readings at the robot's position ``agent`` (..., 2).

        Args:
            agent: Where the robot is (..., 2), metres.
            landmarks: True landmark positions (..., n, 2), metres.
            occupancy: True tile occupancy (..., n_tiles), +1 / −1.
            meas_noise: The step's landmark noise draws (..., n, 2), metres.
            map_noise: The step's tile noise draws (..., n_tiles).
            centres: Tile centres (n_tiles, 2), metres.

        Returns:
            The readings.

        """
        measured = in_fov(agent, landmarks, self.sensor)
        seen = tiles_in_fov(agent, centres, self.sensor)
        return ExplorationReading(landmarks + meas_noise, measured, occupancy + map_noise, seen)


def make_exploration_sensor(
    sensor: AnalyticExplorationSensor | None, config: ExplorationConfig
) -> AnalyticExplorationSensor:
    """The sensor object an environment reads with: ``sensor`` as given, or the analytic one of ``config``."""
    if sensor is None:
        return AnalyticExplorationSensor(config.sensor)
    if not callable(getattr(sensor, "read", None)):
        raise TypeError(
            f"sensor_model must have a read(agent, landmarks, occupancy, meas_noise, map_noise, centres) method "
            f"returning an ExplorationReading (as AnalyticExplorationSensor), got {type(sensor).__name__}"
        )
    return sensor


def update_from_reading(
    state: JointState, agent: np.ndarray, reading: ExplorationReading, config: ExplorationConfig, centres: np.ndarray
) -> tuple[JointState, JointStep]:
    """:func:`joint_update` with one step's :class:`ExplorationReading` at the believed position ``agent``."""
    return joint_update(
        state,
        agent,
        reading.landmark_z,
        reading.landmark_measured,
        reading.tile_z,
        reading.tiles_read,
        config,
        centres,
        reading.landmark_var,
    )


def joint_step(
    state: JointState,
    action: np.ndarray,
    landmarks: np.ndarray,
    occupancy: np.ndarray,
    meas_noise: np.ndarray,
    map_noise: np.ndarray,
    config: ExplorationConfig,
    centres: np.ndarray,
    sensor: AnalyticExplorationSensor | None = None,
) -> tuple[JointState, JointStep]:
    """Move, read landmarks and tiles with ``sensor``, and update (:func:`joint_update`).

    Order (as docs/METHOD.md §3 for the landmarks): move x' = x + 3a; the sensor's readings
    at x' (default :class:`AnalyticExplorationSensor`: landmarks inside the hard FoV give
    z = y + v, tiles inside it z = m + v); then both filters.
    """
    sensor = make_exploration_sensor(sensor, config)
    agent = move(state.agent, action, config.action_scale, 0.0)
    reading = sensor.read(agent, landmarks, occupancy, meas_noise, map_noise, centres)
    return update_from_reading(state, agent, reading, config, centres)


def weighted_terms(r_land: Any, r_map: Any, config: ExplorationConfig) -> tuple[Any, Any]:
    """The two reward terms ρ α_land r_land and (1 − ρ) α_map r_map; the reward is their sum."""
    return config.rho * config.alpha_land * r_land, (1.0 - config.rho) * config.alpha_map * r_map


def joint_observation(state: JointState, config: ExplorationConfig, t: Any = 0) -> dict[str, np.ndarray]:
    """The Dict observation of a (batch of) state(s) at step(s) ``t`` (used with ``config.time_input``)."""
    obs = {
        "landmarks": obs_layout.build(state.agent, state.info, state.mean),
        "map": map_image(state.xi, state.map_info, config.map, config.horizon),
    }
    if config.time_input:
        left = (config.horizon - np.asarray(t, dtype=np.float64)) / config.horizon
        obs["time"] = left.reshape(*state.agent.shape[:-1], 1).astype(np.float32)
    return obs


def map_metrics(state: JointState, occupancy: np.ndarray) -> dict[str, np.ndarray]:
    """Coverage, map error (unknown read as free) and map error over the measured tiles."""
    estimate = estimate_occupancy(state.map_mean, state.count)
    return {
        "coverage": coverage(state.count),
        "map_error": map_error(estimate, occupancy),
        "map_error_observed": map_error(estimate, occupancy, observed_only=True),
    }
