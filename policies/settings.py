"""PPO settings: one dataclass that is the single source of every training option.

Each field of :class:`PPOSettings` is documented in its ``Attributes:`` section,
checked by a shared validator of :mod:`sim.config` and turned into a command-line
flag by :func:`add_settings_arguments` (``n_epochs`` -> ``--n-epochs``, help text
from the field's documentation, default from the field), so a new setting needs
one line of code and one of documentation. The policies, PPO and its settings are
described in docs/METHOD.md §5.
"""

from __future__ import annotations

import argparse
import inspect
import re
import typing
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Any

from stable_baselines3.common.utils import LinearSchedule

from sim.config import (
    check_finite,
    check_fraction,
    check_non_negative,
    check_non_negative_int,
    check_positive,
    check_positive_int,
)


@dataclass(frozen=True)
class PPOSettings:
    """PPO hyper-parameters and the training loop's settings (docs/METHOD.md §5).

    The defaults are the project's fast setup: a native batched environment with
    64 environments, minibatches of 256, 3 epochs and a learning rate of 3e-3
    decaying to a tenth, and one torch thread. They are the winner of the
    time-to-quality sweep (``scripts/sweeps/time_to_quality.toml``, docs/SCALE_OUT.md):
    PPO-att reaches the paper's reward at 5 landmarks in about half the CPU time of
    the committed models' settings (64 × 32 steps, batch 1024, 10 epochs, lr 2e-3
    constant), which ``scripts/sweeps/pretrained.toml`` pins for those models.

    Attributes:
        n_envs: Environments stepped in parallel in one batched environment.
        n_steps: Steps per environment in each rollout; a rollout holds
            n_envs × n_steps environment steps.
        batch_size: Minibatch size of the PPO update, samples.
        n_epochs: Passes over each rollout in the PPO update.
        learning_rate: Adam step size at the start of the run.
        lr_final_fraction: The step size decays linearly to this fraction of
            learning_rate over the run (1 keeps it constant).
        gamma: Discount factor per environment step.
        gae_lambda: λ of generalized advantage estimation.
        clip_range: PPO's clip ε of the probability ratio.
        ent_coef: Weight of the entropy bonus in the loss.
        vf_coef: Weight of the value loss in the loss.
        max_grad_norm: Gradients are clipped to this global L2 norm.
        log_std_init: Initial log standard deviation of the Gaussian policy, in
            log units of the normalized action (0: std 1, SB3's default).
        torch_threads: torch intra-op threads (0: torch's default). One: on the
            shared reference machine of two cores, two threads took over 12 times
            the CPU time to the paper's reward (docs/SCALE_OUT.md); run parallel
            trainings rather than more threads.
        eval_every: Environment steps between validation evaluations (the best
            model is the best of them).
        eval_episodes: Validation episodes per evaluation (per landmark count
            when training on several).
        checkpoint_every: Environment steps between checkpoints (evaluations
            checkpoint too).

    """

    n_envs: int = 64
    n_steps: int = 32
    batch_size: int = 256
    n_epochs: int = 3
    learning_rate: float = 3e-3
    lr_final_fraction: float = 0.1
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    log_std_init: float = 0.0
    torch_threads: int = 1
    eval_every: int = 50_000
    eval_episodes: int = 100
    checkpoint_every: int = 50_000

    def __post_init__(self) -> None:
        for f in fields(self):
            check, label = CHECKS[f.name]
            check(label or f.name, getattr(self, f.name))

    def ppo_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``stable_baselines3.PPO`` for these settings."""
        return {
            "n_steps": self.n_steps,
            "batch_size": self.batch_size,
            "n_epochs": self.n_epochs,
            "learning_rate": (
                self.learning_rate
                if self.lr_final_fraction == 1.0
                else LinearSchedule(self.learning_rate, self.learning_rate * self.lr_final_fraction, 1.0)
            ),
            "gamma": self.gamma,
            "gae_lambda": self.gae_lambda,
            "clip_range": self.clip_range,
            "ent_coef": self.ent_coef,
            "vf_coef": self.vf_coef,
            "max_grad_norm": self.max_grad_norm,
        }

    @property
    def rollout_steps(self) -> int:
        """Environment steps per rollout (``n_envs × n_steps``); runs end on a multiple of it."""
        return self.n_envs * self.n_steps


CHECKS: dict[str, tuple[Callable[[str, Any], None], str | None]] = {
    "n_envs": (check_positive_int, None),
    "n_steps": (check_positive_int, None),
    "batch_size": (check_positive_int, None),
    "n_epochs": (check_positive_int, None),
    "learning_rate": (check_positive, None),
    "lr_final_fraction": (check_fraction, None),
    "gamma": (check_fraction, None),
    "gae_lambda": (check_fraction, None),
    "clip_range": (check_positive, None),
    "ent_coef": (check_non_negative, None),
    "vf_coef": (check_positive, None),
    "max_grad_norm": (check_positive, None),
    "log_std_init": (check_finite, None),
    "torch_threads": (check_non_negative_int, "torch_threads (0: torch's default)"),
    "eval_every": (check_positive_int, None),
    "eval_episodes": (check_positive_int, None),
    "checkpoint_every": (check_positive_int, None),
}
"""The validator of each field of :class:`PPOSettings` and the name its errors give (None: the field's)."""


PAPER_SETTINGS = PPOSettings(n_envs=1, n_steps=2048, batch_size=64, n_epochs=10, learning_rate=3e-4, torch_threads=0)
"""The paper's setup: SB3's PPO defaults on one environment (torch_threads 0 = torch's default)."""


def field_docs(cls: type) -> dict[str, str]:
    """The documentation of each field of the dataclass ``cls``, from its Google ``Attributes:`` section.

    Returns:
        Field name -> its text, continuation lines joined by single spaces.

    """
    docs: dict[str, str] = {}
    lines = (inspect.getdoc(cls) or "").splitlines()
    try:
        start = lines.index("Attributes:") + 1
    except ValueError:
        return docs
    current = None
    for line in lines[start:]:
        if line and not line.startswith(" "):
            break  # the next section
        entry = re.match(r"^    (\w+): (.*)$", line)
        if entry:
            current = entry.group(1)
            docs[current] = entry.group(2).strip()
        elif current and line.startswith("        "):
            docs[current] += " " + line.strip()
        elif not line.strip():
            current = None
    return docs


def flag_name(field_name: str) -> str:
    """The command-line flag of a settings field (``n_epochs`` -> ``--n-epochs``)."""
    return "--" + field_name.replace("_", "-")


def add_settings_arguments(parser: argparse.ArgumentParser | argparse._ArgumentGroup, cls: type = PPOSettings) -> None:
    """Add one flag per field of the dataclass ``cls`` to ``parser``.

    Each flag's type comes from the field's type hint, its help from the field's
    documentation and its default from the field; the parsed value is ``None``
    when the flag is not given (see :func:`settings_from_args`).
    """
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    for f in fields(cls):
        kind = hints[f.name]
        text = docs.get(f.name, "").replace("%", "%%")
        parser.add_argument(
            flag_name(f.name),
            type=kind,
            default=None,
            metavar=kind.__name__.upper(),
            help=f"{text} (default {f.default})",
        )


def settings_from_args(args: argparse.Namespace, base: PPOSettings | None = None) -> PPOSettings:
    """``base`` (default: :class:`PPOSettings`'s defaults) with the flags given on the command line.

    Raises:
        ValueError: If a value is out of its range (the validator names the field).

    """
    given = {f.name: getattr(args, f.name, None) for f in fields(PPOSettings)}
    return with_overrides(base or PPOSettings(), **given)


def with_overrides(settings: PPOSettings, **overrides: Any) -> PPOSettings:
    """``settings`` with the non-None ``overrides`` applied."""
    return replace(settings, **{k: v for k, v in overrides.items() if v is not None})
