"""Frozen configuration of the landmark localization task.

Every default comes from docs/METHOD.md §1 (the paper's Sec. IV-A). Lengths are in
metres (the paper's "units"), times in environment steps. The validators at the end
of this file serve every configuration of the project.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, Literal

import numpy as np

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
        _set(self, "sigma", check_positive("sigma", self.sigma))
        _set(self, "kappa", check_positive("kappa", self.kappa))
        _set(self, "probit_shift", check_finite("probit_shift", self.probit_shift))
        _set(self, "fov_shape", check_choice("fov_shape", self.fov_shape, FOV_SHAPES))
        _set(self, "fov_size", check_positive("fov_size", self.fov_size))

    @property
    def measurement_info(self) -> float:
        """Information of one measurement per axis, 1/m² (M = I₂ / sigma²)."""
        return 1.0 / self.sigma**2


# Episode presets of docs/METHOD.md §1: landmark count -> (horizon in steps, bound in metres).
# 3, 5 and 8 are the paper's; 12 and 16 keep its 8-landmark density (8 / 24² = 1/72
# landmarks per m², so bound = 12 √(n / 8), rounded to 1 mm) and time per landmark
# (18 / 8 = 2.25 steps, so horizon = 2.25 n).
PRESETS: dict[int, tuple[int, float]] = {
    3: (8, 8.0),
    5: (15, 10.0),
    8: (18, 12.0),
    12: (27, 14.697),
    16: (36, 16.971),
}


def preset_horizon_bound(n_landmarks: int) -> tuple[int, float]:
    """Horizon and bound for ``n_landmarks``: the presets, interpolated otherwise.

    Args:
        n_landmarks: Number of landmarks (positive).

    Returns:
        ``(horizon, bound)``: the preset for 3, 5, 8, 12 and 16; linear
        interpolation between neighbouring presets (horizon rounded half to even,
        bound to 1 mm) for the counts between; the nearest segment's slope
        beyond them (horizon at least 2 steps, bound at least 4 m).

    """
    n_landmarks = check_positive_int("n_landmarks", n_landmarks)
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
    """One landmark localization task (docs/METHOD.md §1).

    Attributes:
        n_landmarks: Number of landmarks n.
        horizon: Episode length, steps.
        bound: Landmarks are drawn uniform in [−bound, bound]², metres.
        agent_start_bound: The agent starts uniform in [−a, a]², metres.
        action_scale: Velocity per unit action, metres per step (u = scale · a).
        motion_noise: Std of Gaussian noise on each position update, metres per
            axis per step (0 disables it).
        init_info: Initial information per landmark and axis, 1/m²: a scalar for
            the uniform case (0.5) or one value per landmark (paper Fig. 4).
        sensor: The sensor and its field of view.
        high_info_prob: Training randomization: the probability that an episode
            gives one random landmark the initial information ``high_info``.
        high_info: That landmark's initial information per axis, 1/m².
        sensed_info_weight: Weight, dimensionless, of the sensed information in the
            reward: the log-det gain of what the sensor really measured, each
            detection with its own V (docs/METHOD.md §4), added to the soft-FoV gain.
            0, the paper's reward, leaves the soft-FoV gain alone. Both terms use
            only what the robot itself knows (its detections, their V and its
            estimated position).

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
    sensed_info_weight: float = 0.0

    def __post_init__(self) -> None:
        _set(self, "n_landmarks", check_positive_int("n_landmarks", self.n_landmarks))
        _set(self, "horizon", check_positive_int("horizon", self.horizon))
        _set(self, "bound", check_positive("bound", self.bound))
        _set(self, "agent_start_bound", check_positive("agent_start_bound", self.agent_start_bound))
        _set(self, "action_scale", check_positive("action_scale", self.action_scale))
        _set(self, "motion_noise", check_non_negative("motion_noise", self.motion_noise))
        if isinstance(self.init_info, tuple):
            if len(self.init_info) != self.n_landmarks:
                raise ValueError(
                    f"init_info needs one value per landmark ({self.n_landmarks}), got {len(self.init_info)}"
                )
            _set(self, "init_info", tuple(check_positive("init_info", v) for v in self.init_info))
        else:
            _set(self, "init_info", check_positive("init_info", self.init_info))
        _set(self, "high_info", check_positive("high_info", self.high_info))
        _set(self, "high_info_prob", check_fraction("high_info_prob", self.high_info_prob))
        _set(self, "sensed_info_weight", check_non_negative("sensed_info_weight", self.sensed_info_weight))
        if not isinstance(self.sensor, SensorConfig):
            raise ValueError(f"sensor must be a SensorConfig, got {_describe(self.sensor)}")

    @classmethod
    def preset(cls, n_landmarks: int, **overrides: object) -> TaskConfig:
        """The preset configuration for ``n_landmarks`` (docs/METHOD.md §1) with optional overrides."""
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

    def reset_limits(self) -> tuple[float, float]:
        """Allowed ranges of the positions ``reset(options=...)`` may fix, metres per coordinate.

        Returns:
            ``(agent, landmarks)``: a start within ±agent keeps every position the
            agent can reach in the episode (full speed, 10-sigma motion noise) inside
            :attr:`position_limit`; landmarks within ±landmarks keep their estimates
            (drawn 10 sigma around them at most) inside it too.

        """
        limit = self.position_limit
        agent = limit - self.action_scale * self.horizon - 10.0 * self.motion_noise * math.sqrt(self.horizon)
        return agent, limit - 10.0 * self.sensor.sigma

    def info_limit(self, init_info_max: float | None = None) -> float:
        """Upper bound on any diagonal information entry, 1/m²."""
        if init_info_max is None:
            values = self.init_info if isinstance(self.init_info, tuple) else (self.init_info,)
            init_info_max = max(values)
            if self.high_info_prob > 0:
                init_info_max = max(init_info_max, self.high_info)
        start = init_info_max
        return float(start + self.horizon * self.sensor.measurement_info)


def _set(config: object, name: str, value: object) -> None:
    """Store a validated (normalized) field of a frozen dataclass."""
    object.__setattr__(config, name, value)


# -- shared validators ------------------------------------------------------------------------
# Every configuration of the project (task, sensor, planners, PPO settings) checks its
# fields with these. Numpy scalars pass wherever Python numbers do; bools and strings
# never pass. Each returns the value as a plain Python int or float, so a config can
# store it in that form (JSON-ready).


def _describe(value: object) -> str:
    return f"{value!r} ({type(value).__name__})"


def _is_bool(value: object) -> bool:
    return isinstance(value, (bool, np.bool_))


def check_number(
    name: str,
    value: object,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    allowed: str | None = None,
) -> float:
    """Validate a finite real number in an interval and return it as a Python float.

    Args:
        name: The field's name, quoted in the message.
        value: The value to check (a Python or numpy real number; not a bool or a string).
        low: Lower end of the allowed range, or None for none.
        high: Upper end of the allowed range, or None for none.
        low_open: Exclude ``low`` itself.
        high_open: Exclude ``high`` itself.
        allowed: How to describe the range in the message (derived from the ends if None).

    Raises:
        ValueError: Naming ``name``, the allowed range and the value given.

    """
    if allowed is None:
        parts = []
        if low is not None:
            parts.append(f"{'>' if low_open else '>='} {low:g}")
        if high is not None:
            parts.append(f"{'<' if high_open else '<='} {high:g}")
        allowed = "a finite number" + (" " + " and ".join(parts) if parts else "")
    ok = isinstance(value, numbers.Real) and not _is_bool(value) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value < high if high_open else value <= high
    if not ok:
        raise ValueError(f"{name} must be {allowed}, got {_describe(value)}")
    return float(value)


def check_integer(name: str, value: object, *, low: int = 0) -> int:
    """Validate an integer >= ``low`` (Python or numpy; not a bool, float or string) and return it as int.

    Raises:
        ValueError: Naming ``name``, the allowed range and the value given.

    """
    if not isinstance(value, numbers.Integral) or _is_bool(value) or value < low:
        allowed = "a positive integer (1, 2, ...)" if low == 1 else f"an integer >= {low}"
        raise ValueError(f"{name} must be {allowed}, got {_describe(value)}")
    return int(value)


def check_choice(name: str, value: object, choices: tuple[str, ...]) -> str:
    """Validate that ``value`` is one of the strings ``choices`` and return it.

    Raises:
        ValueError: Naming ``name`` and the choices.

    """
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {_describe(value)}")
    return value


def check_finite(name: str, value: object) -> float:
    """Validate any finite real number; returns it as a float."""
    return check_number(name, value)


def check_positive(name: str, value: object) -> float:
    """Validate a finite number > 0; returns it as a float."""
    return check_number(name, value, low=0.0, low_open=True)


def check_non_negative(name: str, value: object) -> float:
    """Validate a finite number >= 0; returns it as a float."""
    return check_number(name, value, low=0.0)


def check_fraction(name: str, value: object) -> float:
    """Validate a number in [0, 1]; returns it as a float."""
    return check_number(name, value, low=0.0, high=1.0, allowed="a number in [0, 1]")


def check_positive_int(name: str, value: object) -> int:
    """Validate an integer >= 1; returns it as an int."""
    return check_integer(name, value, low=1)


def check_non_negative_int(name: str, value: object) -> int:
    """Validate an integer >= 0; returns it as an int."""
    return check_integer(name, value, low=0)


# -- keyword arguments from config fields -----------------------------------------------------
# An environment's task keywords are the fields of its frozen configuration, so the list
# of keywords and the fields they set cannot drift apart.


def config_keywords(cls: type, nested: Mapping[str, type]) -> dict[str, tuple[str, ...]]:
    """The keywords that set the fields of dataclass ``cls`` and of its nested dataclasses.

    Args:
        cls: The outer frozen dataclass.
        nested: Fields of ``cls`` that hold a dataclass themselves, by field name
            (their class); each of their fields becomes a keyword of its own.

    Returns:
        ``{keyword: path}``: the outer fields first (``("horizon",)``), then the
        nested ones in order (``("sensor", "sigma")``). A nested field whose name
        is taken already gets its holder's name as a prefix (the map's ``sigma``
        becomes ``map_sigma`` beside the sensor's ``sigma``).

    """
    table: dict[str, tuple[str, ...]] = {f.name: (f.name,) for f in fields(cls) if f.name not in nested}
    for holder, inner in nested.items():
        for f in fields(inner):
            table[f.name if f.name not in table else f"{holder}_{f.name}"] = (holder, f.name)
    return table


def check_keywords(given: Mapping[str, Any], valid: Mapping[str, Any] | tuple[str, ...], what: str) -> None:
    """Refuse keywords outside ``valid``, naming them and listing the valid ones.

    Raises:
        TypeError: For unknown keywords (as Python does for a function's own).

    """
    unknown = sorted(set(given) - set(valid))
    if unknown:
        raise TypeError(f"{what} got unknown keyword(s) {unknown}; valid keywords: {list(valid)}")


def build_config(cls: type, nested: Mapping[str, type], values: Mapping[str, Any], what: str) -> Any:
    """An instance of ``cls`` from keywords of :func:`config_keywords` (unset fields keep their defaults).

    Args:
        cls: The outer frozen dataclass.
        nested: Its dataclass fields, as in :func:`config_keywords`.
        values: Keyword values.
        what: How messages name the caller (``"LandmarkLocalization2D-v0"``).

    Raises:
        TypeError: For unknown keywords, listing the valid ones.
        ValueError: From the dataclasses' own validation.

    """
    table = config_keywords(cls, nested)
    check_keywords(values, table, what)
    outer: dict[str, Any] = {}
    inner: dict[str, dict[str, Any]] = {holder: {} for holder in nested}
    for keyword, value in values.items():
        path = table[keyword]
        if len(path) == 1:
            outer[path[0]] = value
        else:
            inner[path[0]][path[1]] = value
    return cls(**outer, **{holder: nested[holder](**inner[holder]) for holder in nested})
