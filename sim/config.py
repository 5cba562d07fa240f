"""Frozen configuration of the landmark localization task.

Every default comes from ``SPEC.md`` §1 (the paper's Sec. IV-A). Lengths are in
metres (the paper's "units"), times in environment steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

FovShape = Literal["disc", "square"]
FOV_SHAPES: tuple[str, ...] = ("disc", "square")


@dataclass(frozen=True)
class SensorConfig:
    """Range-bearing sensor with a limited, softened field of view.

    Attributes:
        sigma: Measurement noise std per axis, metres (V = sigma² I₂).
        kappa: Smoothing width of the probit soft FoV, metres.
        probit_shift: Offset inside erf of the paper's probit, dimensionless
            (Φ(d) = ½[1 + erf(d / (√2 κ) − shift)]).
        fov_shape: ``"disc"`` (radius ``fov_size``) or ``"square"`` (half-side
            ``fov_size``, the ground footprint of a downward camera).
        fov_size: Disc radius or square half-side, metres.

    """

    sigma: float = 0.5
    kappa: float = 0.5
    probit_shift: float = 2.0
    fov_shape: FovShape = "disc"
    fov_size: float = 2.0

    def __post_init__(self) -> None:
        check_positive("sigma", self.sigma)
        check_positive("kappa", self.kappa)
        check_positive("fov_size", self.fov_size)
        if not math.isfinite(self.probit_shift):
            raise ValueError(f"probit_shift must be finite, got {self.probit_shift!r}")
        if self.fov_shape not in FOV_SHAPES:
            raise ValueError(f"fov_shape must be one of {FOV_SHAPES}, got {self.fov_shape!r}")

    @property
    def measurement_info(self) -> float:
        """Information of one measurement per axis, 1/m² (M = I₂ / sigma²)."""
        return 1.0 / self.sigma**2


# Episode presets of SPEC §1: landmark count -> (horizon in steps, bound in metres).
PRESETS: dict[int, tuple[int, float]] = {3: (8, 8.0), 5: (15, 10.0), 8: (18, 12.0)}


def preset_horizon_bound(n_landmarks: int) -> tuple[int, float]:
    """Horizon and bound for ``n_landmarks``: SPEC presets, interpolated otherwise.

    Args:
        n_landmarks: Number of landmarks (positive).

    Returns:
        ``(horizon, bound)``: the SPEC preset for 3, 5 and 8; linear interpolation
        between presets (rounded horizon) for 4, 6 and 7; the nearest segment's
        slope beyond them (horizon at least 2 steps, bound at least 4 m).

    """
    check_positive_int("n_landmarks", n_landmarks)
    if n_landmarks in PRESETS:
        return PRESETS[n_landmarks]
    counts = sorted(PRESETS)
    lo, hi = (counts[0], counts[1]) if n_landmarks < counts[1] else (counts[-2], counts[-1])
    for a, b in zip(counts, counts[1:], strict=False):
        if a < n_landmarks < b:
            lo, hi = a, b
    frac = (n_landmarks - lo) / (hi - lo)
    (h0, b0), (h1, b1) = PRESETS[lo], PRESETS[hi]
    horizon = max(2, round(h0 + frac * (h1 - h0)))
    bound = max(4.0, b0 + frac * (b1 - b0))
    return horizon, round(bound, 3)


@dataclass(frozen=True)
class TaskConfig:
    """One landmark localization task (SPEC §1).

    Attributes:
        n_landmarks: Number of landmarks n.
        horizon: Episode length, steps.
        bound: Landmarks are drawn uniform in [−bound, bound]², metres.
        agent_start_bound: The agent starts uniform in [−a, a]², metres.
        action_scale: Velocity per unit action, metres per step (u = scale · a).
        motion_noise: Std of Gaussian noise on each position update, metres per
            axis per step (0 disables it).
        init_info: Initial information per landmark and axis, 1/m²: a scalar for
            the uniform case (SPEC: 0.5) or one value per landmark (paper Fig. 4).
        sensor: The sensor and its field of view.

    """

    n_landmarks: int = 5
    horizon: int = 15
    bound: float = 10.0
    agent_start_bound: float = 2.0
    action_scale: float = 3.0
    motion_noise: float = 0.0
    init_info: float | tuple[float, ...] = 0.5
    sensor: SensorConfig = field(default_factory=SensorConfig)
    high_info_prob: float = 0.0
    high_info: float = 25.0

    def __post_init__(self) -> None:
        check_positive_int("n_landmarks", self.n_landmarks)
        check_positive_int("horizon", self.horizon)
        check_positive("bound", self.bound)
        check_positive("agent_start_bound", self.agent_start_bound)
        check_positive("action_scale", self.action_scale)
        values = self.init_info if isinstance(self.init_info, tuple) else (self.init_info,)
        if isinstance(self.init_info, tuple) and len(values) != self.n_landmarks:
            raise ValueError(f"init_info needs one value per landmark ({self.n_landmarks}), got {len(values)}")
        for value in values:
            check_positive("init_info", value)
        check_positive("high_info", self.high_info)
        check_fraction("high_info_prob", self.high_info_prob)
        check_non_negative("motion_noise", self.motion_noise)

    @classmethod
    def preset(cls, n_landmarks: int, **overrides: object) -> TaskConfig:
        """The SPEC configuration for ``n_landmarks`` with optional overrides."""
        horizon, bound = preset_horizon_bound(n_landmarks)
        base = cls(n_landmarks=n_landmarks, horizon=horizon, bound=bound)
        return replace(base, **overrides) if overrides else base

    def for_landmark_count(self, n_landmarks: int) -> TaskConfig:
        """The same task with ``n_landmarks`` landmarks and that count's preset horizon and bound.

        Every other option (sensor, noise, initial information and its
        randomization, start area, action scale) is kept, so mixed-count training
        and validation face the same task at every count.

        Raises:
            ValueError: If ``init_info`` holds one value per landmark (it cannot follow the count).

        """
        if isinstance(self.init_info, tuple):
            raise ValueError("mixed landmark counts need a scalar init_info (one value for every landmark)")
        horizon, bound = preset_horizon_bound(n_landmarks)
        return replace(self, n_landmarks=n_landmarks, horizon=horizon, bound=bound)

    @property
    def position_limit(self) -> float:
        """A finite bound on every position coordinate the task can reach, metres.

        The agent moves at most ``action_scale`` a step per axis; motion noise and
        estimate noise get a 10-sigma margin (and 10 m at least).
        """
        reach = self.agent_start_bound + self.action_scale * self.horizon
        margin = max(10.0, 10.0 * (self.motion_noise * math.sqrt(self.horizon) + self.sensor.sigma))
        return max(reach, self.bound) + margin

    def info_limit(self, init_info_max: float | None = None) -> float:
        """Upper bound on any diagonal information entry, 1/m²."""
        if init_info_max is None:
            values = self.init_info if isinstance(self.init_info, tuple) else (self.init_info,)
            init_info_max = max(values)
            if self.high_info_prob > 0:
                init_info_max = max(init_info_max, self.high_info)
        start = init_info_max
        return float(start + self.horizon * self.sensor.measurement_info)


def check_positive(name: str, value: float) -> None:
    """Raise a ValueError naming ``name`` unless ``value`` is a finite number > 0."""
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def check_positive_int(name: str, value: int) -> None:
    """Raise a ValueError naming ``name`` unless ``value`` is a positive integer (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")


def check_non_negative(name: str, value: float) -> None:
    """Raise a ValueError naming ``name`` unless ``value`` is a finite number >= 0."""
    if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


def check_non_negative_int(name: str, value: int) -> None:
    """Raise a ValueError naming ``name`` unless ``value`` is an integer >= 0 (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {value!r}")


def check_fraction(name: str, value: float) -> None:
    """Raise a ValueError naming ``name`` unless ``value`` is a number in [0, 1]."""
    if isinstance(value, bool) or not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
        raise ValueError(f"{name} must be a number in [0, 1], got {value!r}")
