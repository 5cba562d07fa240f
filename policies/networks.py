"""Actor-critic networks for SB3: the attention network of SPEC §2 and the MLP baseline.

Both plug into Stable-Baselines3 through ``features_extractor_class`` in
``policy_kwargs`` (see :func:`policy_kwargs`), so a saved model loads in a fresh
process with plain ``PPO.load``. The attention extractor infers the number of
landmarks from each batch, so one model serves any landmark count and is
invariant to the order of the landmarks.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

MODELS: tuple[str, ...] = ("ppo-att", "ppo-mlp")


@dataclass(frozen=True)
class InputScaling:
    """How raw observations are scaled before the networks see them.

    Attributes:
        position_scale: Positions are divided by this, metres.
        log_info: Feed log(Y) instead of Y (Y spans 0.5 to ~80 1/m²).
        relative: Give landmark estimates relative to the agent (μ − x) rather
            than absolute; the attention then sees translation-invariant inputs.

    """

    position_scale: float = 10.0
    log_info: bool = True
    relative: bool = True


def split_landmarks(obs: torch.Tensor, scaling: InputScaling) -> tuple[torch.Tensor, torch.Tensor]:
    """Scaled agent features (B, 2) and per-landmark features (B, n, 4) = (μ, diag Y).

    Args:
        obs: Observations [x, diag(Y), μ], (B, 2 + 4n).
        scaling: The input scaling.

    """
    n = (obs.shape[-1] - 2) // 4
    agent = obs[:, :2]
    info = obs[:, 2 : 2 + 2 * n].reshape(-1, n, 2)
    mean = obs[:, 2 + 2 * n :].reshape(-1, n, 2)
    if scaling.relative:
        mean = mean - agent[:, None, :]
    if scaling.log_info:
        info = torch.log(info.clamp_min(1e-6))
    return agent / scaling.position_scale, torch.cat([mean / scaling.position_scale, info], dim=-1)


class AttentionExtractor(BaseFeaturesExtractor):
    """The paper's attention network (SPEC §2), ending in a 64-unit latent.

    agent x → FC 32 → FC 32 (ReLU) = e_x; each landmark (μ, diag Y) → FC 64 →
    FC 32 (ReLU) = E_l; weights softmax(e_x E_lᵀ / temperature); ReLU of the
    weighted sum of E_l; concat with e_x → FC 64 → FC 64 (ReLU).

    Args:
        observation_space: Any [x, diag(Y), μ] Box; the landmark count is read
            from each batch, not from the space.
        agent_dim: Width of the agent embedding.
        landmark_hidden: Hidden width of the landmark embedding.
        latent_dim: Width of the two output layers (the features dimension).
        temperature: Divisor of the attention logits (SPEC: 4).
        scaling: Input scaling, as a dict of :class:`InputScaling` fields.

    """

    def __init__(
        self,
        observation_space: gym.spaces.Box,
        agent_dim: int = 32,
        landmark_hidden: int = 64,
        latent_dim: int = 64,
        temperature: float = 4.0,
        scaling: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(observation_space, features_dim=latent_dim)
        self.scaling = InputScaling(**(scaling or {}))
        self.temperature = temperature
        self.agent_net = nn.Sequential(nn.Linear(2, agent_dim), nn.ReLU(), nn.Linear(agent_dim, agent_dim), nn.ReLU())
        self.landmark_net = nn.Sequential(
            nn.Linear(4, landmark_hidden), nn.ReLU(), nn.Linear(landmark_hidden, agent_dim), nn.ReLU()
        )
        self.head = nn.Sequential(
            nn.Linear(2 * agent_dim, latent_dim), nn.ReLU(), nn.Linear(latent_dim, latent_dim), nn.ReLU()
        )

    def attention(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Agent embedding (B, 32), attention weights (B, n) and landmark embeddings (B, n, 32)."""
        agent, landmarks = split_landmarks(obs, self.scaling)
        e_x = self.agent_net(agent)
        e_l = self.landmark_net(landmarks)
        weights = torch.softmax(torch.einsum("bd,bnd->bn", e_x, e_l) / self.temperature, dim=-1)
        return e_x, weights, e_l

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        e_x, weights, e_l = self.attention(obs)
        relation = torch.relu(torch.einsum("bn,bnd->bd", weights, e_l))
        return self.head(torch.cat([e_x, relation], dim=-1))


class ScaledFlattenExtractor(BaseFeaturesExtractor):
    """The MLP baseline's input: the same scaling as the attention network, flattened.

    Its features dimension is fixed by the observation space, so an MLP model
    serves only the landmark count it was trained with.
    """

    def __init__(self, observation_space: gym.spaces.Box, scaling: dict[str, Any] | None = None) -> None:
        super().__init__(observation_space, features_dim=int(observation_space.shape[0]))
        self.scaling = InputScaling(**(scaling or {}))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        agent, landmarks = split_landmarks(obs, self.scaling)
        return torch.cat([agent, landmarks.flatten(1)], dim=-1)


def policy_kwargs(model: str, scaling: InputScaling | None = None) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` for ``"ppo-att"`` or ``"ppo-mlp"`` (SPEC §2).

    PPO-att: separate attention extractors for actor and critic, each ending in
    the 64-unit latent, then SB3's linear action and value heads. PPO-mlp:
    separate [512, 256] tanh MLPs.
    """
    scale = asdict(scaling or InputScaling())
    if model == "ppo-att":
        return {
            "features_extractor_class": AttentionExtractor,
            "features_extractor_kwargs": {"scaling": scale},
            "share_features_extractor": False,
            "net_arch": {"pi": [], "vf": []},
        }
    if model == "ppo-mlp":
        return {
            "features_extractor_class": ScaledFlattenExtractor,
            "features_extractor_kwargs": {"scaling": scale},
            "net_arch": {"pi": [512, 256], "vf": [512, 256]},
            "activation_fn": nn.Tanh,
        }
    raise ValueError(f"model must be one of {MODELS}, got {model!r}")
