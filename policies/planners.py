"""Planning baselines of Table I, acting through the same interface as the learned policies.

Every planner here is a batched :data:`policies.rollouts.Actor`: called with the
observations (B, 2 + 4n; layout: :mod:`sim.observation`) of B episodes, it returns their actions (B, 2) in
[−1, 1]. All of them score control sequences with the *planning objective*

    J(u) = log det Y_T − log det Y_0,   Y_T = Y_0 + Σ_k (1 − Φ(d(q(x_k, p), F))) M,
    x_k = x_0 + u_0 + … + u_{k−1},

the differentiable-FoV information of docs/METHOD.md §2-§3 with the landmark points p held
fixed over the horizon (the current estimates μ for iCR and greedy, the true
landmarks for the oracle). :func:`planning_objective` builds it from the single
numpy definition in :mod:`sim.fov` and :mod:`sim.information`;
:func:`planning_objective_torch` is a line-by-line torch translation of the same
formulas, used only where autograd is needed (iCR), and the tests check the two
agree.

Planners:

* :class:`ICRPlanner` — iCR-landmark (Koga et al. 2021; docs/METHOD.md §5): open-loop
  projected gradient ascent on the control sequence from the initial estimates,
  optionally the best of K random restarts (:attr:`ICRConfig.restarts`, :func:`icr_best_of`).
* :class:`OnlineICRPlanner` — the same, re-planned at every step from the current
  estimates over the remaining horizon (receding horizon), warm-started.
* :class:`OraclePlanner` — cross-entropy method over the control sequence with the
  *true* landmark positions, which it receives explicitly at construction.
* :class:`GreedyPlanner` — one-step look-ahead over a grid of actions.
* :class:`RandomPolicy` — uniform random actions.

Open-loop planners plan on the first call of an episode and replay the plan; they
count their calls, so one planner object serves consecutive episodes of the same
horizon (or call :meth:`OpenLoopPlanner.reset`). Every planner draws its randomness
from a generator seeded at construction, so a seeded run is reproducible.

Why one module: the planners share the planning objective (numpy and torch) and the
optimizers (iCR, CEM) above them; each planner class is short, and a reader compares them side by side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from sim import observation as obs_layout
from sim.config import (
    SensorConfig,
    TaskConfig,
    check_integer,
    check_non_negative_int,
    check_number,
    check_positive,
    check_positive_int,
)
from sim.fov import soft_visibility
from sim.fov_torch import soft_visibility_torch
from sim.information import information_update, log_det

# -- the planning objective, numpy (the definition) ----------------------------------------


def rollout_positions(agent: np.ndarray, controls: np.ndarray) -> np.ndarray:
    """Positions x_1 … x_H reached by ``controls`` from ``agent`` (noise-free motion).

    Args:
        agent: Start positions (..., 2), metres.
        controls: Control sequences u (..., H, 2), metres per step (already scaled).

    Returns:
        Positions (..., H, 2).

    """
    return np.asarray(agent)[..., None, :] + np.cumsum(controls, axis=-2)


def planning_objective(
    controls: np.ndarray, agent: np.ndarray, points: np.ndarray, info: np.ndarray, sensor: SensorConfig
) -> np.ndarray:
    """J(u) = log det Y_T − log det Y_0 of control sequences, landmarks held at ``points``.

    Applies :func:`sim.information.information_update` once per step, as the
    environment does, with the visibility of :func:`sim.fov.soft_visibility`.

    Args:
        controls: Control sequences (..., H, 2), metres per step.
        agent: Start positions (..., 2).
        points: Where the landmarks are taken to be, (..., n, 2) (estimates or truth).
        info: Initial information diagonals (..., n, 2), 1/m².
        sensor: Sensor configuration (FoV, κ, M).

    Returns:
        The objective in nats, shape (...).

    """
    positions = rollout_positions(agent, controls)
    y = np.asarray(info, dtype=float)
    for k in range(positions.shape[-2]):
        visibility = soft_visibility(positions[..., k, :], points, sensor)
        y = information_update(y, visibility, sensor.measurement_info)
    return log_det(y) - log_det(np.asarray(info, dtype=float))


# -- the planning objective, torch (a translation of the formulas above, for autograd) -----
def planning_objective_torch(
    controls: torch.Tensor, agent: torch.Tensor, points: torch.Tensor, info: torch.Tensor, sensor: SensorConfig
) -> torch.Tensor:
    """Torch form of :func:`planning_objective` (same arguments, tensors), differentiable in ``controls``.

    The per-step information updates are linear in the visibilities, so their sum
    over the horizon is taken at once: Y_T = Y_0 + (Σ_k visibility_k) M.
    """
    positions = agent[..., None, :] + torch.cumsum(controls, dim=-2)
    visibility = soft_visibility_torch(positions, points[..., None, :, :], sensor)
    y_final = info + visibility.sum(dim=-2)[..., None] * sensor.measurement_info
    return torch.log(y_final).sum(dim=(-2, -1)) - torch.log(info).sum(dim=(-2, -1))


# -- configurations ----------------------------------------------------------------------------
@dataclass(frozen=True)
class ICRConfig:
    """iCR gradient ascent (docs/METHOD.md §5). The defaults are the paper's settings.

    Attributes:
        iterations: Gradient steps per plan.
        step_size: Ascent step, m² per nat (controls in metres per step move by
            ``step_size`` times the gradient in nats per metre).
        online_iterations: Gradient steps per re-plan of the online planner.
        init_range: Range of the random initial controls, as a fraction in (0, 1] of
            the control bound: each initial control is uniform in [−r·s, r·s]² with
            r = ``init_range`` and s the task's action scale, metres per step (1 is the
            paper's "uniform in the control bounds").
        restarts: Independent initial control draws per plan (a count ≥ 1). All K are
            ascended side by side and the plan with the largest planning objective J,
            scored on the planner's own estimates, is kept (best of K); 1 is the
            paper's single ascent. The online planner uses them for its first (cold)
            plan of an episode only; its re-plans are warm-started.

    """

    iterations: int = 100
    step_size: float = 0.005
    online_iterations: int = 100
    init_range: float = 1.0
    restarts: int = 1

    def __post_init__(self) -> None:
        check_positive_int("iterations", self.iterations)
        check_positive_int("online_iterations", self.online_iterations)
        check_positive("step_size", self.step_size)
        check_number("init_range", self.init_range, low=0.0, high=1.0, low_open=True, allowed="a number in (0, 1]")
        check_positive_int("restarts", self.restarts)

    @property
    def gradient_steps(self) -> int:
        """Gradient evaluations of one open-loop plan per episode: ``restarts × iterations`` (the compute budget)."""
        return self.restarts * self.iterations

    def initial_controls(self, rng: np.random.Generator, batch: int, horizon: int, scale: float) -> np.ndarray:
        """Draw the random initial controls of ``batch`` plans: (batch, restarts, horizon, 2), metres per step.

        The draws are nested: restart k of every episode gets the numbers the k-th
        draw of a single-start batch would, so restart 0 is exactly the paper's
        ``rng.uniform(-scale, scale, (batch, horizon, 2))`` and the restarts of K are
        the first K of any larger K (best of K never plans worse J than fewer restarts
        from the same seed).

        Args:
            rng: The planner's generator (advanced by the draw).
            batch: Episodes planned at once.
            horizon: Steps to plan.
            scale: The task's action scale, metres per step.

        """
        reach = self.init_range * scale
        return rng.uniform(-reach, reach, size=(self.restarts, batch, horizon, 2)).transpose(1, 0, 2, 3)


ICR_BEST = ICRConfig(iterations=100, step_size=0.1, init_range=1.0, restarts=64)
"""The ``icr-best`` row of Table I: the best-of-K iCR setting the selection sweep chose.

``python scripts/icr_sweep.py --out outputs/icr_sweep`` (its ``best``): the largest
mean reward relative to the paper's setting on 50 selection episodes per landmark
count (layout seed 41, drawn apart from the test episodes), among the settings within
6400 gradient steps per plan (restarts × iterations; a decision stays below the
oracle's); never tuned on the test episodes. docs/TABLE1.md, "iCR sensitivity".
"""


@dataclass(frozen=True)
class CEMConfig:
    """Cross-entropy method of the oracle planner.

    Attributes:
        samples: Control sequences drawn per iteration and episode (all populations).
        iterations: Refinement iterations.
        populations: Independent sampling distributions per episode; each draws
            ``samples / populations`` sequences an iteration.
        elite_fraction: Share of a population's samples its distribution is refit to.
        init_std: Initial sampling std of each control, as a fraction of the action
            scale (the distribution starts at mean 0).
        min_std: Floor of the sampling std, metres per step, so the search never
            collapses before the last iteration.
        polish_iterations: Projected gradient steps on the best sample after the
            search (0 disables): CEM finds the basin, the gradient its top.
        polish_step: Step size of the polish, m² per nat.

    """

    samples: int = 1000
    iterations: int = 60
    populations: int = 10
    elite_fraction: float = 0.1
    init_std: float = 1.0
    min_std: float = 0.05
    polish_iterations: int = 100
    polish_step: float = 0.05

    def __post_init__(self) -> None:
        check_positive_int("samples", self.samples)
        check_positive_int("iterations", self.iterations)
        check_positive_int("populations", self.populations)
        if self.samples < 2 * self.populations:
            raise ValueError(f"samples ({self.samples}) must be at least 2 per population ({self.populations})")
        check_positive("init_std", self.init_std)
        check_positive("min_std", self.min_std)
        check_positive("polish_step", self.polish_step)
        check_non_negative_int("polish_iterations", self.polish_iterations)
        check_number(
            "elite_fraction", self.elite_fraction, low=0.0, high=1.0, low_open=True, allowed="a number in (0, 1]"
        )

    @property
    def population_samples(self) -> int:
        """Samples each population draws per iteration."""
        return self.samples // self.populations

    @property
    def elites(self) -> int:
        """Elite samples per population and iteration (at least 2, so a std can be fit)."""
        return min(self.population_samples, max(2, math.ceil(self.elite_fraction * self.population_samples)))


@dataclass(frozen=True)
class GreedyConfig:
    """One-step greedy look-ahead.

    Attributes:
        grid_points: Candidate actions per axis, evenly spaced in [−1, 1] (odd
            counts include standing still).
        min_gain: One-step gains below this, nats, count as none; then the planner
            heads for the nearest estimate instead (the FoV tail underflows far away).

    """

    grid_points: int = 9
    min_gain: float = 1e-6

    def __post_init__(self) -> None:
        check_integer("grid_points", self.grid_points, low=2)
        check_positive("min_gain", self.min_gain)


# -- optimizers ----------------------------------------------------------------------------------
def icr_optimize(
    controls: np.ndarray,
    agent: np.ndarray,
    points: np.ndarray,
    info: np.ndarray,
    sensor: SensorConfig,
    iterations: int,
    step_size: float,
    bound: float,
) -> np.ndarray:
    """Projected gradient ascent of :func:`planning_objective_torch` on the controls.

    u ← clip(u + step_size · ∇_u J(u), −bound, bound), ``iterations`` times; the
    episodes of the batch are independent, so the gradient of their summed
    objectives is each one's own gradient.

    Args:
        controls: Initial controls (B, H, 2), metres per step.
        agent: Start positions (B, 2).
        points: Landmark points the plan assumes (B, n, 2).
        info: Initial information diagonals (B, n, 2).
        sensor: Sensor configuration.
        iterations: Gradient steps.
        step_size: Ascent step, m² per nat.
        bound: Control bound per axis, metres per step.

    Returns:
        The optimized controls (B, H, 2), within ``[−bound, bound]``.

    """
    u = torch.tensor(np.clip(controls, -bound, bound), dtype=torch.float64, requires_grad=True)
    x0 = torch.as_tensor(agent, dtype=torch.float64)
    p = torch.as_tensor(points, dtype=torch.float64)
    y0 = torch.as_tensor(info, dtype=torch.float64)
    for _ in range(iterations):
        objective = planning_objective_torch(u, x0, p, y0, sensor).sum()
        (grad,) = torch.autograd.grad(objective, u)
        with torch.no_grad():
            u.add_(step_size * grad).clamp_(-bound, bound)
    return u.detach().numpy()


def icr_best_of(
    initial: np.ndarray,
    agent: np.ndarray,
    points: np.ndarray,
    info: np.ndarray,
    sensor: SensorConfig,
    iterations: int,
    step_size: float,
    bound: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best-of-K iCR: ascend K initial control sequences per episode as one batch, keep the best.

    The K restarts of the B episodes are ascended together by :func:`icr_optimize`
    (B·K independent rows), then scored with :func:`planning_objective` on the same
    ``points`` the ascent used (the planner's estimates, never the truth); each
    episode keeps its restart of largest J (the first one on a tie).

    Args:
        initial: Initial controls (B, K, H, 2), metres per step.
        agent: Start positions (B, 2).
        points: Landmark points the plan assumes (B, n, 2).
        info: Initial information diagonals (B, n, 2).
        sensor: Sensor configuration.
        iterations: Gradient steps.
        step_size: Ascent step, m² per nat.
        bound: Control bound per axis, metres per step.

    Returns:
        ``(controls (B, H, 2), objective (B,), objective of every restart (B, K))``, nats.

    """
    b, k = initial.shape[:2]
    rows = [np.repeat(np.asarray(x, dtype=float), k, axis=0) for x in (agent, points, info)]
    ascended = icr_optimize(initial.reshape(b * k, *initial.shape[2:]), *rows, sensor, iterations, step_size, bound)
    ascended = ascended.reshape(initial.shape)
    objectives = planning_objective(ascended, agent[:, None], points[:, None], info[:, None], sensor)
    best = objectives.argmax(axis=1)
    episodes = np.arange(b)
    return ascended[episodes, best], objectives[episodes, best], objectives


def cem_optimize(
    agent: np.ndarray,
    points: np.ndarray,
    info: np.ndarray,
    sensor: SensorConfig,
    horizon: int,
    bound: float,
    config: CEMConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Cross-entropy search of control sequences maximizing :func:`planning_objective`.

    Each episode runs ``config.populations`` independent diagonal Gaussians over
    its (H, 2) controls, ``samples / populations`` draws each, refit to their
    elites every iteration (several small populations settle in different
    visiting orders, where one large one commits to a single order early).
    Samples are clipped to the bounds; the best sample ever seen is kept and
    finally polished by projected gradient ascent.

    Args:
        agent: Start positions (B, 2).
        points: Landmark points the plan assumes (B, n, 2).
        info: Initial information diagonals (B, n, 2).
        sensor: Sensor configuration.
        horizon: Steps to plan.
        bound: Control bound per axis, metres per step.
        config: CEM settings.
        rng: Generator of the samples.

    Returns:
        ``(controls (B, H, 2), objective (B,))`` of the best sequences.

    """
    b, p = agent.shape[0], config.populations
    s, e = config.population_samples, config.elites
    # Populations are extra batch rows: row r belongs to episode r // p.
    agent_r, points_r, info_r = (np.repeat(x, p, axis=0) for x in (agent, points, info))
    mean = np.zeros((b * p, horizon, 2))
    std = np.full((b * p, horizon, 2), config.init_std * bound)
    best_u = np.zeros((b * p, horizon, 2))
    best_j = np.full(b * p, -np.inf)
    rows = np.arange(b * p)
    for _ in range(config.iterations):
        u = np.clip(mean[:, None] + std[:, None] * rng.standard_normal((b * p, s, horizon, 2)), -bound, bound)
        j = planning_objective(u, agent_r[:, None], points_r[:, None], info_r[:, None], sensor)
        top = np.argpartition(-j, e - 1, axis=1)[:, :e]
        elite = u[rows[:, None], top]
        mean, std = elite.mean(axis=1), np.maximum(elite.std(axis=1), config.min_std)
        arg = j.argmax(axis=1)
        better = j[rows, arg] > best_j
        best_j = np.where(better, j[rows, arg], best_j)
        best_u[better] = u[rows, arg][better]
    winner = best_j.reshape(b, p).argmax(axis=1) + p * np.arange(b)
    best_u, best_j = best_u[winner], best_j[winner]
    if config.polish_iterations:
        steps, step_size = config.polish_iterations, config.polish_step
        polished = icr_optimize(best_u, agent, points, info, sensor, steps, step_size, bound)
        polished_j = planning_objective(polished, agent, points, info, sensor)
        # Keep the polish only where it helped (a step can overshoot on a sharp ridge).
        better = polished_j > best_j
        best_u[better], best_j = polished[better], np.where(better, polished_j, best_j)
    return best_u, best_j


# -- actors -------------------------------------------------------------------------------------
class EpisodicPlanner:
    """State shared by the planners: the task, a seeded generator, the step of the episode and its plan.

    Args:
        task: The task (horizon, action scale, sensor).
        seed: Seed of the planner's generator.

    """

    def __init__(self, task: TaskConfig, seed: int = 0) -> None:
        self.task = task
        self.rng = np.random.default_rng(seed)
        self._step = 0
        self._plan: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the current plan; the next call plans a new episode."""
        self._step = 0
        self._plan = None


class OpenLoopPlanner(EpisodicPlanner):
    """Plans a control sequence at the first step of an episode, then replays it.

    Subclasses implement :meth:`plan`. The planner counts its calls: call k of an
    episode returns the k-th planned action; after ``horizon`` calls the next
    call starts a new episode.
    """

    def plan(self, obs: np.ndarray) -> np.ndarray:
        """Controls (B, H, 2) in metres per step for the episodes starting at ``obs``."""
        raise NotImplementedError

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=float)
        if self._step == 0 or self._plan is None:
            self._plan = self.plan(obs)
        if self._plan.shape[0] != obs.shape[0]:
            raise ValueError(f"planned for {self._plan.shape[0]} episodes, called with {obs.shape[0]}")
        action = self._plan[:, self._step] / self.task.action_scale
        self._step = (self._step + 1) % self.task.horizon
        return np.clip(action, -1.0, 1.0)


class ICRPlanner(OpenLoopPlanner):
    """iCR-landmark: open-loop gradient ascent from the initial estimates (docs/METHOD.md §5).

    Args:
        task: The task.
        config: Iterations and step size.
        seed: Seed of the random initial controls (uniform in the control bounds).

    """

    def __init__(self, task: TaskConfig, config: ICRConfig | None = None, seed: int = 0) -> None:
        super().__init__(task, seed)
        self.config = config or ICRConfig()
        self.last_objective: np.ndarray | None = None
        self.last_restart_objectives: np.ndarray | None = None

    def plan(self, obs: np.ndarray) -> np.ndarray:
        agent, info, mean = obs_layout.split(obs)
        scale, cfg = self.task.action_scale, self.config
        initial = cfg.initial_controls(self.rng, obs.shape[0], self.task.horizon, scale)
        controls, self.last_objective, self.last_restart_objectives = icr_best_of(
            initial, agent, mean, info, self.task.sensor, cfg.iterations, cfg.step_size, scale
        )
        return controls


class OraclePlanner(OpenLoopPlanner):
    """Open-loop cross-entropy planner that knows the true landmark positions (the ceiling row).

    The true positions are an explicit constructor argument, one layout per
    episode of the batch in the order the observations will come in; the planner
    checks the batch size on every plan. Everything else it reads from the
    observation like the other actors (start position, initial information).

    Args:
        task: The task.
        landmarks: True landmarks of the batch's episodes, (B, n, 2).
        config: CEM settings.
        seed: Seed of the CEM samples.

    """

    def __init__(self, task: TaskConfig, landmarks: np.ndarray, config: CEMConfig | None = None, seed: int = 0) -> None:
        super().__init__(task, seed)
        landmarks = np.asarray(landmarks, dtype=float)
        if landmarks.ndim != 3 or landmarks.shape[1:] != (task.n_landmarks, 2):
            raise ValueError(f"landmarks must be (B, {task.n_landmarks}, 2), got shape {landmarks.shape}")
        self.landmarks = landmarks
        self.config = config or CEMConfig()
        self.last_objective: np.ndarray | None = None

    @classmethod
    def for_episodes(
        cls, task: TaskConfig, episodes: list[dict[str, Any]], config: CEMConfig | None = None, seed: int = 0
    ) -> OraclePlanner:
        """The oracle for episode layouts ``[{"landmarks": ..., "agent": ...}, ...]`` (run in this order)."""
        return cls(task, np.array([ep["landmarks"] for ep in episodes], dtype=float), config, seed)

    def plan(self, obs: np.ndarray) -> np.ndarray:
        if obs.shape[0] != self.landmarks.shape[0]:
            raise ValueError(
                f"oracle knows {self.landmarks.shape[0]} episode layouts, called with {obs.shape[0]} observations"
            )
        agent, info, _ = obs_layout.split(obs)
        controls, objective = cem_optimize(
            agent, self.landmarks, info, self.task.sensor, self.task.horizon, self.task.action_scale,
            self.config, self.rng,
        )  # fmt: skip
        self.last_objective = objective
        return controls


class OnlineICRPlanner(EpisodicPlanner):
    """iCR re-planned at every step over the remaining horizon from the current estimates.

    The first plan of an episode starts from random controls like
    :class:`ICRPlanner`; each later plan starts from the previous one shifted by a
    step (warm start). Only its first control is executed.

    Args:
        task: The task.
        config: Step size and ``online_iterations`` per re-plan.
        seed: Seed of the random initial controls.

    """

    def __init__(self, task: TaskConfig, config: ICRConfig | None = None, seed: int = 0) -> None:
        super().__init__(task, seed)
        self.config = config or ICRConfig()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=float)
        agent, info, mean = obs_layout.split(obs)
        scale, horizon = self.task.action_scale, self.task.horizon
        iterations, step_size = self.config.online_iterations, self.config.step_size
        if self._step == 0 or self._plan is None:
            initial = self.config.initial_controls(self.rng, obs.shape[0], horizon, scale)
            self._plan = icr_best_of(initial, agent, mean, info, self.task.sensor, iterations, step_size, scale)[0]
        else:
            self._plan = icr_optimize(
                self._plan[:, 1:], agent, mean, info, self.task.sensor, iterations, step_size, scale
            )
        self._step = (self._step + 1) % horizon
        return np.clip(self._plan[:, 0] / scale, -1.0, 1.0)


class GreedyPlanner:
    """One-step greedy: the grid action with the largest one-step planning objective.

    Where no candidate gains at least ``min_gain`` (every estimate is far outside
    the FoV's reach), it moves at full speed toward the nearest estimate, so the
    floor row is not just standing still.

    Args:
        task: The task.
        config: Candidate grid and gain threshold.

    """

    def __init__(self, task: TaskConfig, config: GreedyConfig | None = None) -> None:
        self.task = task
        self.config = config or GreedyConfig()
        axis = np.linspace(-1.0, 1.0, self.config.grid_points)
        self.candidates = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1).reshape(-1, 2)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        agent, info, mean = obs_layout.split(np.asarray(obs, dtype=float))
        controls = self.task.action_scale * self.candidates[None, :, None, :]  # (1, C, 1, 2): one step
        gains = planning_objective(controls, agent[:, None], mean[:, None], info[:, None], self.task.sensor)
        best = self.candidates[gains.argmax(axis=1)]
        offsets = mean - agent[:, None]
        nearest = offsets[np.arange(len(agent)), np.linalg.norm(offsets, axis=-1).argmin(axis=1)]
        toward = nearest / self.task.action_scale
        # Full speed along the direction, or exactly onto the estimate if it is within one step.
        toward = toward / np.maximum(np.abs(toward).max(axis=-1, keepdims=True), 1.0)
        stuck = gains.max(axis=1) < self.config.min_gain
        return np.where(stuck[:, None], toward, best)


class RandomPolicy:
    """Uniform random actions in [−1, 1]² (the floor row).

    Args:
        seed: Seed of the generator.

    """

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def actions(self, batch: int) -> np.ndarray:
        """``batch`` uniform draws (batch, 2): the rule without an observation, shared by the exploration task."""
        return self.rng.uniform(-1.0, 1.0, size=(batch, 2))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.actions(np.asarray(obs).shape[0])


PLANNERS: tuple[str, ...] = ("icr", "icr-best", "icr-online", "oracle", "greedy", "random")
"""Names of the planning baselines, as used in results files and ``--methods``.

``icr`` is iCR with the given (default: the paper's) settings, ``icr-best`` iCR with
:data:`ICR_BEST` (best of K restarts, chosen on selection episodes).
"""


def make_planner(
    name: str,
    task: TaskConfig,
    episodes: list[dict[str, Any]],
    seed: int = 0,
    icr: ICRConfig | None = None,
    cem: CEMConfig | None = None,
    greedy: GreedyConfig | None = None,
    icr_best: ICRConfig = ICR_BEST,
) -> Any:
    """Build the planner ``name`` for a batch of ``episodes`` (the oracle reads their true layouts).

    ``icr`` and ``icr-online`` use the settings ``icr`` (default: the paper's),
    ``icr-best`` uses ``icr_best`` (default: :data:`ICR_BEST`).

    Raises:
        ValueError: For an unknown name.

    """
    if name == "icr":
        return ICRPlanner(task, icr, seed)
    if name == "icr-best":
        return ICRPlanner(task, icr_best, seed)
    if name == "icr-online":
        return OnlineICRPlanner(task, icr, seed)
    if name == "oracle":
        return OraclePlanner.for_episodes(task, episodes, cem, seed)
    if name == "greedy":
        return GreedyPlanner(task, greedy)
    if name == "random":
        return RandomPolicy(seed)
    raise ValueError(f"unknown planner {name!r}; choose from {PLANNERS}")
