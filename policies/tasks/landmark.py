"""The landmark localization task's part of training (docs/METHOD.md §5): options, flags, env, network, validation.

A run of this task trains ``ppo-att`` or ``ppo-mlp`` on :class:`sim.vec_env.LandmarkVecEnv`,
on one landmark count or on a mix of counts (ppo-att only), with the paper's analytic
sensor or the calibrated 2-D twin of a MuJoCo preset, and validates on seeded layouts
of each count (:data:`VALIDATION_SEED`, never the test episodes).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from policies.episodes import EpisodeSet, generate_episode_sets
from policies.networks import MODELS, policy_class, policy_kwargs
from policies.rollouts import model_actor, run_batch
from policies.settings import PPOSettings
from sim import observation as obs_layout
from sim.config import FOV_SHAPES, SensorConfig, TaskConfig, check_positive_int
from sim.landmark_env import make_task
from sim.sensor_model import SENSOR_MODELS, load_calibration, make_sensor_model
from sim.vec_env import COUNT_SAMPLINGS, LandmarkVecEnv

__all__ = [
    "ADVANTAGE_NORMS",
    "LANDMARK_TASK",
    "LandmarkOptions",
    "LandmarkTask",
    "PerCountAdvantages",
    "make_env",
    "new_model",
    "normalize_per_group",
    "training_task",
    "validate",
    "validation_set",
]

VALIDATION_SEED = 7
"""Seed of the validation layouts used to pick the best model (never the test episodes')."""

VALIDATION_NOISE_SEED = 1_000_000
"""Base seed of the validation episodes' estimate and sensor noise."""

ADVANTAGE_NORMS = ("batch", "count")
"""Advantage normalizations of :class:`LandmarkOptions` (``advantage_norm``)."""


@dataclass(frozen=True)
class LandmarkOptions:
    """What a landmark-task run trains.

    Attributes:
        model: ``"ppo-att"`` or ``"ppo-mlp"``.
        task: Training task (with several landmark counts: the largest count's).
        landmark_counts: Landmark counts of mixed-count training (ppo-att only),
            or None for ``task.n_landmarks`` alone.
        count_sampling: How mixed-count training draws an episode's count, one of
            :data:`sim.vec_env.COUNT_SAMPLINGS` (``"episode"``, the default: uniformly;
            ``"step"``: probability ∝ 1 / horizon, the same share of steps per count).
        advantage_norm: How advantages are normalized before each update, one of
            :data:`ADVANTAGE_NORMS` (``"batch"``, the default: SB3's per-minibatch
            normalization only; ``"count"``: first to zero mean and unit standard
            deviation within each landmark count of the rollout, mixed counts only).
        count_input: The attention networks read the landmark count
            (:class:`policies.networks.AttentionNetwork`, mixed counts only).
        sensor_model: The sensor model (:data:`sim.sensor_model.SENSOR_MODELS`: ``"paper"``,
            the default, or the calibrated 2-D twin of a MuJoCo preset, which needs the
            camera footprint as FoV).

    """

    kind: ClassVar[str] = "landmark"

    model: str = "ppo-att"
    task: TaskConfig = field(default_factory=TaskConfig)
    landmark_counts: tuple[int, ...] | None = None
    count_sampling: str = "episode"
    advantage_norm: str = "batch"
    count_input: bool = False
    sensor_model: str = "paper"

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"model of the landmark task must be one of {MODELS}, got {self.model!r}")
        if self.sensor_model not in SENSOR_MODELS:
            raise ValueError(f"sensor model must be one of {list(SENSOR_MODELS)}, got {self.sensor_model!r}")
        if self.sensor_model != "paper":
            make_sensor_model(self.sensor_model, self.task.sensor)  # the twin needs the camera footprint as FoV
        mixed = bool(self.landmark_counts) and len(set(self.landmark_counts)) > 1
        if self.count_sampling not in COUNT_SAMPLINGS:
            raise ValueError(f"count sampling must be one of {COUNT_SAMPLINGS}, got {self.count_sampling!r}")
        if self.count_sampling != "episode" and not mixed:
            raise ValueError("count sampling other than 'episode' needs several landmark counts")
        if self.advantage_norm not in ADVANTAGE_NORMS:
            raise ValueError(f"advantage norm must be one of {ADVANTAGE_NORMS}, got {self.advantage_norm!r}")
        if self.advantage_norm != "batch" and not mixed:
            raise ValueError("advantage norm other than 'batch' needs several landmark counts")
        if self.count_input and not mixed:
            raise ValueError("count input needs several landmark counts (one count per model needs no count input)")
        if self.landmark_counts and self.model != "ppo-att":
            raise ValueError("training on several landmark counts needs the attention policy (ppo-att)")
        if self.landmark_counts:
            for n in self.landmark_counts:
                check_positive_int("landmark count", n)
            object.__setattr__(self, "landmark_counts", tuple(self.landmark_counts))

    @property
    def counts(self) -> tuple[int, ...]:
        """The landmark counts it trains on."""
        return self.landmark_counts or (self.task.n_landmarks,)


def training_task(counts: tuple[int, ...] | list[int], **options: Any) -> TaskConfig:
    """The training task for the landmark ``counts`` (the largest count's; see :class:`LandmarkOptions`).

    Args:
        counts: One landmark count, or several for mixed-count training.
        options: Keyword arguments of :func:`sim.landmark_env.make_task`
            (``horizon``, ``bound``, ``fov_shape``, ...); None values keep its
            defaults (the presets of docs/METHOD.md §1–3).

    Raises:
        ValueError: For an invalid option, or ``horizon``/``bound`` with several counts.

    """
    given = {k: v for k, v in options.items() if v is not None}
    if len(set(counts)) > 1 and ({"horizon", "bound"} & given.keys()):
        raise ValueError(
            "--horizon and --bound follow each count's preset (docs/METHOD.md §1–3) when training on several counts"
        )
    for n in counts:
        check_positive_int("n_landmarks", n)
    return make_task(max(counts), **given)


def make_env(
    task: TaskConfig,
    settings: PPOSettings,
    seed: int,
    landmark_counts: tuple[int, ...] | None = None,
    count_sampling: str = "episode",
    sensor_model: str = "paper",
) -> VecEnv:
    """The training environment: a monitored batched env seeded with ``seed``."""
    venv = LandmarkVecEnv(
        settings.n_envs,
        task=task,
        landmark_counts=landmark_counts,
        count_sampling=count_sampling,
        sensor_model=sensor_model,
    )
    venv.seed(seed)
    return VecMonitor(venv)


def new_model(
    model: str,
    env: VecEnv,
    settings: PPOSettings,
    seed: int,
    tensorboard_log: str | Path | None = None,
    count_input: bool = False,
) -> PPO:
    """An untrained SB3 PPO of ``model`` (``"ppo-att"`` or ``"ppo-mlp"``) on ``env`` with ``settings``.

    ``count_input``: the attention networks read the landmark count (:func:`policies.networks.policy_kwargs`).
    """
    return PPO(
        policy_class(model),
        env,
        seed=seed,
        device="cpu",
        policy_kwargs={**policy_kwargs(model, count_input=count_input), "log_std_init": settings.log_std_init},
        tensorboard_log=None if tensorboard_log is None else str(tensorboard_log),
        verbose=0,
        **settings.ppo_kwargs(),
    )


def validation_set(task: TaskConfig, n_episodes: int) -> EpisodeSet:
    """Validation layouts for ``task`` (a fixed seed, distinct from the test episodes')."""
    base = generate_episode_sets([task.n_landmarks], n_episodes, VALIDATION_SEED)[task.n_landmarks]
    return EpisodeSet(task.n_landmarks, task.horizon, task.bound, base.episodes)


def validate(model: PPO, task: TaskConfig, episodes: EpisodeSet, sensor_model: str = "paper") -> dict[str, float]:
    """Deterministic reward and MAE of ``model`` on the validation episodes (with the run's sensor model)."""
    seeds = [VALIDATION_NOISE_SEED + i for i in range(len(episodes.episodes))]
    results = run_batch(model_actor(model), task, episodes.episodes, seeds, sensor_model=sensor_model)
    return {
        "reward_mean": float(np.mean([r.reward for r in results])),
        "reward_std": float(np.std([r.reward for r in results])),
        "mae": float(np.mean([r.mae for r in results])),
    }


def normalize_per_group(advantages: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """Advantages shifted and scaled to zero mean and unit std within each group.

    Args:
        advantages: Advantages, any shape.
        groups: Integer group of each advantage (same shape), e.g. its landmark count.

    Returns:
        The normalized advantages (same shape); a group of one sample becomes 0.

    """
    a = np.asarray(advantages, dtype=float).ravel()
    _, inverse = np.unique(np.asarray(groups).ravel(), return_inverse=True)
    n = np.bincount(inverse)
    mean = np.bincount(inverse, weights=a) / n
    var = np.bincount(inverse, weights=(a - mean[inverse]) ** 2) / n
    return ((a - mean[inverse]) / (np.sqrt(var[inverse]) + 1e-8)).reshape(np.shape(advantages))


class PerCountAdvantages(BaseCallback):
    """Normalizes each rollout's advantages within each landmark count before the update (docs/METHOD.md §5).

    The count of a sample is the number of real (information > 0) slots of its
    observation. SB3's minibatch normalization still follows; it only rescales
    what is already about zero mean and unit std.
    """

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        buffer = self.model.rollout_buffer
        counts = obs_layout.padding_mask(obs_layout.split(buffer.observations).info).sum(axis=-1)
        buffer.advantages[...] = normalize_per_group(buffer.advantages, counts)


class LandmarkTask:
    """The landmark task of :data:`policies.tasks.TASKS` (see :class:`policies.tasks.Task`)."""

    name = "landmark"
    options_type = LandmarkOptions
    models = MODELS
    default_model = "ppo-att"
    default_settings = PPOSettings()
    option_names = (
        "sensor_model",
        "count_sampling",
        "advantage_norm",
        "count_input",
        "horizon",
        "bound",
        "fov_shape",
        "fov_size",
        "motion_noise",
        "high_info_prob",
        "sensed_info_weight",
    )
    sweep_options: Mapping[str, type | tuple[type, ...]] = {
        "horizon": int,
        "bound": (int, float),
        "fov_shape": str,
        "fov_size": (int, float),
        "motion_noise": (int, float),
        "high_info_prob": (int, float),
        "sensed_info_weight": (int, float),
        "count_sampling": str,
        "advantage_norm": str,
        "count_input": bool,
        "sensor_model": str,
    }
    flags: Mapping[str, str] = {
        "landmark_counts": "--landmarks",
        "count_sampling": "--count-sampling",
        "advantage_norm": "--advantage-norm",
        "count_input": "--count-input",
        "sensor_model": "--sensor-model",
        "task.n_landmarks": "--landmarks",
        "task.horizon": "--horizon",
        "task.bound": "--bound",
        "task.motion_noise": "--motion-noise",
        "task.high_info_prob": "--high-info-prob",
        "task.sensed_info_weight": "--sensed-info-weight",
        "task.sensor.fov_shape": "--fov-shape",
        "task.sensor.fov_size": "--fov-size",
    }
    later_options: Mapping[str, Any] = {
        "count_sampling": "episode",
        "advantage_norm": "batch",
        "count_input": False,
        "sensor_model": "paper",
        "task.sensed_info_weight": 0.0,
    }

    def add_arguments(self, parser: argparse._ArgumentGroup) -> None:
        """Add the task's own flags of ``train.py`` (all default None: not given)."""
        task, sensor = TaskConfig(), SensorConfig()
        add = parser.add_argument
        add(
            "--sensor-model",
            choices=SENSOR_MODELS,
            default=None,
            help="the sensor: 'paper' (default, the paper's analytic sensor) or the calibrated 2-D twin of a MuJoCo "
            "preset (its detection rule, V and own-pose error; the FoV defaults to the camera footprint, a square "
            "of half-side 2 m; docs/METHOD.md §7)",
        )
        add(
            "--count-sampling",
            choices=COUNT_SAMPLINGS,
            default=None,
            help="with several --landmarks: draw each episode's count uniformly ('episode', the default) or "
            "with probability ∝ 1/horizon, the same share of steps per count ('step'; docs/METHOD.md §5)",
        )
        add(
            "--advantage-norm",
            choices=ADVANTAGE_NORMS,
            default=None,
            help="with several --landmarks: normalize advantages per minibatch only ('batch', the default) or "
            "first within each landmark count of a rollout ('count'; docs/METHOD.md §5)",
        )
        add(
            "--count-input",
            action="store_const",
            const=True,
            default=None,
            help="with several --landmarks: the attention networks also read the landmark count (docs/METHOD.md §5)",
        )
        add("--horizon", type=int, default=None, help="steps per episode (default: the preset, docs/METHOD.md §1–3)")
        add(
            "--bound",
            type=float,
            default=None,
            help="landmark area half-width, m (default: the preset, docs/METHOD.md §1–3)",
        )
        add("--fov-shape", choices=FOV_SHAPES, default=None, help=f"field of view (default {sensor.fov_shape})")
        add(
            "--fov-size",
            type=float,
            default=None,
            help=f"disc radius or square half-side, m (default {sensor.fov_size})",
        )
        add(
            "--motion-noise",
            type=float,
            default=None,
            help=f"motion noise std per axis per step, m (default {task.motion_noise})",
        )
        add(
            "--high-info-prob",
            type=float,
            default=None,
            help="beyond the paper: probability that an episode starts with one landmark at information "
            f"{task.high_info} (default {task.high_info_prob})",
        )
        add(
            "--sensed-info-weight",
            type=float,
            default=None,
            help="beyond the paper: weight of the sensed information (the log-det gain of I/V per real detection) "
            f"added to the reward (default {task.sensed_info_weight}: the paper's soft-FoV reward alone; "
            "docs/METHOD.md §4)",
        )

    def options(self, values: Mapping[str, Any]) -> LandmarkOptions:
        """The options of ``train.py``'s values (``model``, ``landmarks`` and :attr:`option_names`; None: default).

        A twin sensor without FoV values trains with the camera footprint it sees.

        Raises:
            ValueError: For a bad option (naming it).

        """
        counts = tuple(sorted(set(values.get("landmarks") or [5])))
        sensor_model = values.get("sensor_model") or "paper"
        if sensor_model not in SENSOR_MODELS:
            raise ValueError(f"sensor model must be one of {list(SENSOR_MODELS)}, got {sensor_model!r}")
        fov_shape, fov_size = values.get("fov_shape"), values.get("fov_size")
        if sensor_model != "paper" and fov_shape is None and fov_size is None:
            fov_shape, fov_size = "square", load_calibration(sensor_model).footprint_half_side
        task = training_task(
            counts,
            horizon=values.get("horizon"),
            bound=values.get("bound"),
            fov_shape=fov_shape,
            fov_size=fov_size,
            motion_noise=values.get("motion_noise"),
            high_info_prob=values.get("high_info_prob"),
            sensed_info_weight=values.get("sensed_info_weight"),
        )
        return LandmarkOptions(
            values.get("model") or self.default_model,
            task,
            landmark_counts=counts if len(counts) > 1 else None,
            count_sampling=values.get("count_sampling") or "episode",
            advantage_norm=values.get("advantage_norm") or "batch",
            count_input=bool(values.get("count_input")),
            sensor_model=sensor_model,
        )

    def default_out(self, options: LandmarkOptions, seed: int) -> Path:
        return Path("runs") / options.model / f"n{'-'.join(map(str, options.counts))}" / f"seed{seed}"

    def identity(self, options: LandmarkOptions, seed: int, settings: dict[str, Any]) -> dict[str, Any]:
        return {
            "model": options.model,
            "seed": seed,
            "landmark_counts": list(options.landmark_counts) if options.landmark_counts else None,
            "task": asdict(options.task),
            "settings": settings,
            "count_sampling": options.count_sampling,
            "advantage_norm": options.advantage_norm,
            "count_input": options.count_input,
            "sensor_model": options.sensor_model,
        }

    def manifest_fields(self, options: LandmarkOptions, seed: int) -> tuple[dict[str, Any], dict[str, Any]]:
        mixed = (
            {
                "count_sampling": options.count_sampling,
                "advantage_norm": options.advantage_norm,
                "count_input": options.count_input,
            }
            if options.landmark_counts
            else {}
        )
        return {"model": options.model, "seed": seed}, {
            "task": asdict(options.task),
            "landmark_counts": list(options.landmark_counts) if options.landmark_counts else None,
            **({"sensor_model": options.sensor_model} if options.sensor_model != "paper" else {}),
            **mixed,
        }

    def make_env(self, options: LandmarkOptions, settings: PPOSettings, seed: int) -> VecEnv:
        return make_env(
            options.task, settings, seed, options.landmark_counts, options.count_sampling, options.sensor_model
        )

    def new_model(
        self, options: LandmarkOptions, env: VecEnv, settings: PPOSettings, seed: int, tensorboard_log: Path | None
    ) -> PPO:
        return new_model(options.model, env, settings, seed, tensorboard_log, count_input=options.count_input)

    def validators(self, options: LandmarkOptions, settings: PPOSettings) -> list[tuple[str, Callable]]:
        tasks = (
            [options.task.for_landmark_count(n) for n in options.counts] if options.landmark_counts else [options.task]
        )
        out = []
        for t in tasks:
            episodes = validation_set(t, settings.eval_episodes)
            out.append((str(t.n_landmarks), lambda m, t=t, e=episodes: validate(m, t, e, options.sensor_model)))
        return out

    def callbacks(self, options: LandmarkOptions) -> list[BaseCallback]:
        return [PerCountAdvantages()] if options.advantage_norm == "count" else []

    def summary(self, options: LandmarkOptions, final: Mapping[str, Any]) -> tuple[str, str]:
        return f"n={'-'.join(map(str, options.counts))}", f"MAE {final['mae']:.3f}"


LANDMARK_TASK = LandmarkTask()
"""The landmark task."""
