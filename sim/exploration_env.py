"""``JointExploration2D-v0``: joint map exploration and landmark localization (paper Sec. III-D).

A point robot flies over a 30 × 30 m area of unit tiles for 15 steps. Landmarks follow
the landmark task exactly (:func:`sim.information.filter_update`); the map follows
:mod:`sim.exploration`. The reward is ρ α_land r_land + (1 − ρ) α_map r_map. The step is
one pure function (:func:`joint_step`) over leading batch dimensions, used by the
gymnasium environment and by the batched :class:`ExplorationVecEnv`, which therefore
give the same trajectories for the same seeds. Method: docs/METHOD.md §8; choices
(layouts, normalizers, observation scaling): docs/EXPLORATION.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.wrappers import TimeLimit
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from sim import observation as obs_layout
from sim.config import SensorConfig, check_fraction, check_positive, check_positive_int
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
    tile_centres,
    tile_visibility,
    tiles_in_fov,
    validate_obstacles,
)
from sim.fov import in_fov
from sim.information import filter_update
from sim.landmark_env import check_action, mean_absolute_error
from sim.vec_env import ArrayVecEnv, check_actions

ALPHA_LAND = 1.0
"""Normalizer of the landmark term: 1, so r_land keeps the landmark task's scale (reward ~ 30)."""

ALPHA_MAP = 0.027
"""Normalizer of the map term: E[R_land] / E[R_map] of the random policy on the training
distribution (episode sums, measured by :func:`calibrate_normalizers` with 2000 episodes,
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


def make_config(
    rho: float = 0.2,
    tile: float = 1.0,
    n_landmarks: int = 5,
    horizon: int = 15,
    sigma: float = 0.5,
    map_sigma: float = 0.5,
    kappa: float = 0.5,
    fov_shape: str = "disc",
    fov_size: float = 2.0,
    alpha_land: float = ALPHA_LAND,
    alpha_map: float = ALPHA_MAP,
    cluster_prob: float = 0.0,
    cluster_size: float = 5.0,
    time_input: bool = False,
) -> ExplorationConfig:
    """An :class:`ExplorationConfig` from the environment's keyword arguments."""
    return ExplorationConfig(
        rho=rho,
        time_input=time_input,
        n_landmarks=n_landmarks,
        horizon=horizon,
        cluster_prob=cluster_prob,
        cluster_size=cluster_size,
        alpha_land=alpha_land,
        alpha_map=alpha_map,
        sensor=SensorConfig(sigma=sigma, kappa=kappa, fov_shape=fov_shape, fov_size=fov_size),
        map=MapConfig(tile=tile, sigma=map_sigma),
    )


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


def joint_step(
    state: JointState,
    action: np.ndarray,
    landmarks: np.ndarray,
    occupancy: np.ndarray,
    meas_noise: np.ndarray,
    map_noise: np.ndarray,
    config: ExplorationConfig,
    centres: np.ndarray,
) -> tuple[JointState, JointStep]:
    """Move, measure landmarks and tiles with the analytic sensor, and update (:func:`joint_update`).

    Order (as docs/METHOD.md §3 for the landmarks): move x' = x + 3a; landmarks inside the hard
    FoV give z = y + v; tiles inside the hard FoV give z = m + v; then both filters.
    """
    sensor = config.sensor
    agent = move(state.agent, action, config.action_scale, 0.0)
    measured = in_fov(agent, landmarks, sensor)
    seen = tiles_in_fov(agent, centres, sensor)
    return joint_update(state, agent, landmarks + meas_noise, measured, occupancy + map_noise, seen, config, centres)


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


# -- the gymnasium environment ---------------------------------------------------------------
class JointExploration2DEnv(gym.Env):
    """Explore a tiled map and localize landmarks at once (paper Sec. III-D, IV-D).

    Observation ``Dict(landmarks=[x, diag Y, μ], map=(ξ, Ȳ) image flat)``; action in
    [−1, 1]², scaled by 3 m a step. Episodes terminate after ``horizon`` steps.

    ``reset(options=...)`` accepts ``"landmarks"`` (n×2), ``"agent"`` ([x, y]) and
    ``"obstacles"`` (K×4 rectangles [x0, y0, x1, y1] inside the area).

    ``info`` of ``step`` carries ``reward_terms`` ({"land", "map"}: the weighted terms,
    summing to the reward), ``r_land`` and ``r_map`` (the unweighted log-det gains),
    ``coverage``, ``map_error``, ``map_error_observed``, ``mae``, ``landmarks``,
    ``estimates``, ``information``, ``agent`` and ``measured``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        rho: float = 0.2,
        tile: float = 1.0,
        n_landmarks: int = 5,
        horizon: int = 15,
        sigma: float = 0.5,
        map_sigma: float = 0.5,
        kappa: float = 0.5,
        fov_shape: str = "disc",
        fov_size: float = 2.0,
        alpha_land: float = ALPHA_LAND,
        alpha_map: float = ALPHA_MAP,
        cluster_prob: float = 0.0,
        cluster_size: float = 5.0,
        time_input: bool = False,
        render_mode: str | None = None,
        config: ExplorationConfig | None = None,
    ) -> None:
        """Create the environment (``config`` overrides the other task arguments)."""
        self.config = config or make_config(
            rho,
            tile,
            n_landmarks,
            horizon,
            sigma,
            map_sigma,
            kappa,
            fov_shape,
            fov_size,
            alpha_land,
            alpha_map,
            cluster_prob,
            cluster_size,
            time_input,
        )
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.observation_space = observation_space(self.config)
        self.action_space = ACTION_SPACE
        self.centres = tile_centres(self.config.map)
        self._episode: ExplorationEpisode | None = None
        self.state: JointState | None = None
        self._trajectory: list[np.ndarray] = []

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        # Options first: a refused reset leaves the environment (and its generator) as it was.
        fixed = parse_reset_options(options or {}, self.config)
        super().reset(seed=seed)
        self._episode = ep = sample_episode(self.np_random, self.config, **fixed)
        self.state = initial_state(ep.agent, ep.mean, self.config, self.centres)
        self.t = 0
        self._trajectory = [ep.agent.copy()]
        return joint_observation(self.state, self.config, self.t), self._info_dict()

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        action = self._checked_action(action)
        ep = self._episode
        self.state, out = joint_step(
            self.state,
            action,
            ep.landmarks,
            ep.occupancy,
            ep.meas_noise[self.t],
            ep.map_noise[self.t],
            self.config,
            self.centres,
        )
        return self._step_result(out)

    def _checked_action(self, action: Any) -> np.ndarray:
        """``action`` as a checked array, once the episode has begun and before its end."""
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        if self.t >= self.config.horizon:
            raise RuntimeError("episode is over (horizon reached); call reset()")
        return check_action(action)

    def _step_result(
        self, out: JointStep, **extra: Any
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Advance the clock after an update of ``self.state``; the step's return with ``extra`` in ``info``."""
        self.t += 1
        self._trajectory.append(self.true_agent.copy())
        land, mapped = weighted_terms(float(out.r_land), float(out.r_map), self.config)
        info = self._info_dict()
        info.update(
            reward_terms={"land": land, "map": mapped},
            r_land=float(out.r_land),
            r_map=float(out.r_map),
            measured=out.measured.copy(),
            **extra,
        )
        obs = joint_observation(self.state, self.config, self.t)
        return obs, land + mapped, self.t >= self.config.horizon, False, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._episode is None:
            return None
        return render_map(self.state, self._episode, self.config)

    @property
    def true_agent(self) -> np.ndarray:
        """The robot's true position (2,); the belief's ``state.agent`` is where it believes it is (the same in 2-D)."""
        return self.state.agent

    @property
    def episode(self) -> ExplorationEpisode:
        """The current episode (true landmarks, obstacles, noise)."""
        return self._episode

    @property
    def trajectory(self) -> np.ndarray:
        """Agent positions since reset, (t + 1, 2)."""
        return np.array(self._trajectory)

    def _info_dict(self) -> dict[str, Any]:
        s, ep = self.state, self._episode
        metrics = {k: float(v) for k, v in map_metrics(s, ep.occupancy).items()}
        return {
            "landmarks": ep.landmarks.copy(),
            "estimates": s.mean.copy(),
            "information": s.info.copy(),
            "agent": self.true_agent.copy(),
            "estimated_agent": s.agent.copy(),
            "mae": float(mean_absolute_error(ep.landmarks, s.mean)),
            **metrics,
        }


def render_map(state: JointState, episode: ExplorationEpisode, config: ExplorationConfig, px: int = 8) -> np.ndarray:
    """An RGB frame (H·px, W·px, 3), y up, of the estimated map and the landmarks.

    Tiles: grey unknown, white free, black occupied; true landmarks green, estimates
    blue, the agent red.
    """
    h, w = config.map.shape
    est = estimate_occupancy(state.map_mean, state.count).reshape(h, w)
    rgb = np.full((h, w, 3), 160, dtype=np.uint8)
    rgb[est == -1] = 255
    rgb[est == 1] = 30
    frame = np.repeat(np.repeat(rgb, px, axis=0), px, axis=1)

    def dot(p: np.ndarray, colour: tuple[int, int, int], r: int = 3) -> None:
        c, rw = int(p[0] / config.map.tile * px), int(p[1] / config.map.tile * px)
        frame[max(rw - r, 0) : max(rw + r, 0), max(c - r, 0) : max(c + r, 0)] = colour

    for y in episode.landmarks:
        dot(y, (0, 170, 0))
    for m in state.mean:
        dot(m, (0, 0, 220), 2)
    dot(state.agent, (220, 0, 0), 4)
    return np.ascontiguousarray(frame[::-1])


# -- the batched environment -----------------------------------------------------------------
class ExplorationVecEnv(ArrayVecEnv):
    """N joint exploration environments stepped as one batch through :func:`joint_step`.

    Each environment draws its episodes from its own generator, seeded through
    :meth:`seed` (SB3) exactly as a ``JointExploration2DEnv`` is through
    ``reset(seed=...)``, so N single environments and this batch give the same
    trajectories. After a step, ``last_r_land``, ``last_r_map`` (B,) hold the unweighted
    gains; an episode's end adds ``mae``, ``coverage``, ``map_error``,
    ``map_error_observed``, ``r_land`` and ``r_map`` (episode sums) to its info.

    Args:
        num_envs: Number of environments.
        config: The task; if None, built from ``env_kwargs`` as the gymnasium
            environment's keyword arguments.
        auto_reset: Reset an environment when its episode ends (SB3's convention).

    """

    render_mode = None

    def __init__(
        self, num_envs: int, config: ExplorationConfig | None = None, auto_reset: bool = True, **env_kwargs: Any
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs <= 0:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.config = config or make_config(**env_kwargs)
        super().__init__(num_envs, observation_space(self.config), ACTION_SPACE)
        c, b = self.config, num_envs
        n, h, n_m = c.n_landmarks, c.horizon, c.map.n_tiles
        self.centres = tile_centres(c.map)
        self._rngs: list[np.random.Generator | None] = [None] * b
        self.landmarks = np.zeros((b, n, 2))
        self.occupancy = -np.ones((b, n_m))
        self.obstacles: list[np.ndarray] = [np.zeros((0, 4))] * b
        self.meas_noise = np.zeros((b, h, n, 2))
        self.map_noise = np.zeros((b, h, n_m))
        self.state = initial_state(np.zeros((b, 2)), np.zeros((b, n, 2)), c, self.centres)
        self.t = np.zeros(b, dtype=np.int64)
        self.sum_land = np.zeros(b)
        self.sum_map = np.zeros(b)
        self.last_r_land = np.zeros(b)
        self.last_r_map = np.zeros(b)
        self.last_measured = np.zeros((b, n), dtype=bool)
        self._rows = np.arange(b)
        self._actions: np.ndarray | None = None
        self.auto_reset = auto_reset

    def _reset_env(self, i: int) -> None:
        seed = self._seeds[i]
        if seed is not None or self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random(seed)
        fixed = parse_reset_options(self._options[i], self.config)
        ep = sample_episode(self._rngs[i], self.config, **fixed)
        self.landmarks[i], self.occupancy[i], self.obstacles[i] = ep.landmarks, ep.occupancy, ep.obstacles
        self.meas_noise[i], self.map_noise[i] = ep.meas_noise, ep.map_noise
        fresh = initial_state(ep.agent, ep.mean, self.config, self.centres)
        for name in JointState.__dataclass_fields__:
            getattr(self.state, name)[i] = getattr(fresh, name)
        self.t[i] = 0
        self.sum_land[i] = self.sum_map[i] = 0.0
        self._seeds[i] = None
        self._options[i] = {}

    def reset(self) -> dict[str, np.ndarray]:
        for i in range(self.num_envs):
            self._reset_env(i)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return joint_observation(self.state, self.config, self.t)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = check_actions(actions, self.num_envs)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("call step_async() before step_wait()")
        k, rows = self.t, self._rows
        if np.any(k >= self.config.horizon):
            raise RuntimeError("some environments finished their episode; call reset() first")
        self.state, out = joint_step(
            self.state,
            self._actions,
            self.landmarks,
            self.occupancy,
            self.meas_noise[rows, k],
            self.map_noise[rows, k],
            self.config,
            self.centres,
        )
        self.t += 1
        self.last_r_land, self.last_r_map, self.last_measured = out.r_land, out.r_map, out.measured
        self.sum_land += out.r_land
        self.sum_map += out.r_map
        land, mapped = weighted_terms(out.r_land, out.r_map, self.config)
        rewards = (land + mapped).astype(np.float32)
        dones = self.t >= self.config.horizon
        obs = joint_observation(self.state, self.config, self.t)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if dones.any():
            metrics = map_metrics(self.state, self.occupancy)
            mae = mean_absolute_error(self.landmarks, self.state.mean)
            for i in np.flatnonzero(dones):
                infos[i] = {
                    "terminal_observation": {key: value[i].copy() for key, value in obs.items()},
                    "TimeLimit.truncated": False,
                    "mae": float(mae[i]),
                    "r_land": float(self.sum_land[i]),
                    "r_map": float(self.sum_map[i]),
                    **{key: float(value[i]) for key, value in metrics.items()},
                }
                if self.auto_reset:
                    self._reset_env(i)
            if self.auto_reset:
                obs = joint_observation(self.state, self.config, self.t)
        self._actions = None
        return obs, rewards, dones, infos


def calibrate_normalizers(config: ExplorationConfig | None = None, episodes: int = 2000, seed: int = 0) -> dict:
    """Mean episode sums of r_land and r_map under uniform random actions, and α_map from them.

    α_land stays 1 (the landmark task's scale); α_map = E[R_land] / E[R_map] makes both
    terms equal in mean under the random policy (docs/EXPLORATION.md).
    """
    config = replace(config or ExplorationConfig(), alpha_land=1.0, alpha_map=1.0)
    venv = ExplorationVecEnv(episodes, config=config, auto_reset=False)
    venv.seed(seed)
    venv.reset()
    rng = np.random.default_rng(seed)
    for _ in range(config.horizon):
        venv.step(rng.uniform(-1.0, 1.0, size=(episodes, 2)))
    land, mapped = float(venv.sum_land.mean()), float(venv.sum_map.mean())
    return {"episodes": episodes, "seed": seed, "R_land": land, "R_map": mapped, "alpha_map": land / mapped}


def make_time_limited(**kwargs: Any) -> gym.Env:
    """Entry point of ``JointExploration2D-v0``: the environment under a TimeLimit at its own horizon."""
    env = JointExploration2DEnv(**kwargs)
    return TimeLimit(env, max_episode_steps=env.config.horizon)
