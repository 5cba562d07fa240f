"""The joint exploration network (paper Sec. III-D, docs/METHOD.md §8) as an SB3 features extractor.

Two branches, joined before two fully connected layers:

- landmarks: the attention network of :class:`policies.networks.AttentionNetwork`
  without its last fully connected layer (agent and landmark embeddings, attention,
  then one FC 64, ReLU);
- map: the 2-channel image (ξ, Ȳ) through two convolutions (ReLU) and a flatten.

The concatenated features go through SB3's ``net_arch`` of two 64-unit ReLU layers, one
stack for the actor and one for the critic; with ``share_features_extractor=False``
the actor and the critic have their own branches too, as in the landmark task. The
policy is SB3's ``MultiInputPolicy`` over the ``Dict`` observation of
``JointExploration2D-v0``; a saved model loads with plain ``PPO.load``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from policies.networks import AttentionNetwork, InputScaling
from sim.config import check_positive_int
from sim.exploration import unflatten_map

JOINT_SCALING = {"position_scale": 15.0, "log_info": True, "relative": True}
"""Input scaling of the landmark branch: positions over 15 m (half the 30 m area)."""


def map_side(map_space: spaces.Box) -> int:
    """Tiles per side of the flat (2 · H · W, H = W) map observation.

    Raises:
        ValueError: If the size is not 2 · side².

    """
    n = int(map_space.shape[0]) // 2
    side = math.isqrt(n)
    if len(map_space.shape) != 1 or side * side * 2 != int(map_space.shape[0]):
        raise ValueError(f"the map observation must be flat of size 2·H·W with H = W, got shape {map_space.shape}")
    return side


class LandmarkBranch(nn.Module):
    """The attention network up to (and including) its first head layer: (B, 2 + 4n) -> (B, 64)."""

    def __init__(self, scaling: InputScaling, **attention: Any) -> None:
        super().__init__()
        self.net = AttentionNetwork(groups=1, scaling=scaling, **attention)
        # The joint network drops the attention network's last layer (paper Sec. III-D).
        self.net.head2 = None
        self.out_dim = self.net.latent_dim

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        e_x, weights, e_l = self.net.attention(obs)
        relation = torch.relu((weights.unsqueeze(-1) * e_l).sum(-2))
        return torch.relu(self.net.head1(torch.cat([e_x, relation], dim=-1)))[0]


class MapBranch(nn.Module):
    """Two convolutions (ReLU) and a flatten over the (B, 2, H, W) map image."""

    def __init__(
        self, side: int, channels: tuple[int, int] = (8, 16), kernels: tuple[int, int] = (4, 3), pool: int = 1
    ) -> None:
        super().__init__()
        self.side = side
        # Averaging pool x pool tiles first cuts the convolutions' cost by pool² (docs/EXPLORATION.md).
        self.cnn = nn.Sequential(
            *([nn.AvgPool2d(pool)] if pool > 1 else []),
            nn.Conv2d(2, channels[0], kernels[0], stride=2),
            nn.ReLU(),
            nn.Conv2d(channels[0], channels[1], kernels[1], stride=2),
            nn.ReLU(),
            nn.Flatten(),
        )
        try:
            with torch.no_grad():
                self.out_dim = int(self.cnn(torch.zeros(1, 2, side, side)).shape[1])
        except RuntimeError:
            raise ValueError(
                f"a {side} × {side} map pooled by {pool} is too small for convolutions of kernels {kernels}"
            ) from None

    def forward(self, flat: torch.Tensor) -> torch.Tensor:
        return self.cnn(unflatten_map(flat, (self.side, self.side)))


class JointFeaturesExtractor(BaseFeaturesExtractor):
    """Landmark attention features (64) concatenated with the flattened map convolutions.

    Args:
        observation_space: ``Dict(landmarks=Box(2 + 4n), map=Box(2 · H · W))``.
        scaling: :class:`policies.networks.InputScaling` fields of the landmark branch.
        channels: Output channels of the two convolutions.
        kernels: Their kernel sizes (stride 2 each).
        attention: Further :class:`AttentionNetwork` arguments.

    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        scaling: dict[str, Any] | None = None,
        channels: tuple[int, int] = (8, 16),
        kernels: tuple[int, int] = (4, 3),
        attention: dict[str, Any] | None = None,
        pool: int = 1,
    ) -> None:
        if not isinstance(observation_space, spaces.Dict) or set(observation_space.spaces) != {"landmarks", "map"}:
            raise ValueError(f"need a Dict observation space with keys landmarks and map, got {observation_space}")
        side = map_side(observation_space["map"])
        landmark = LandmarkBranch(InputScaling(**{**JOINT_SCALING, **(scaling or {})}), **(attention or {}))
        map_branch = MapBranch(side, tuple(channels), tuple(kernels), pool)
        super().__init__(observation_space, features_dim=landmark.out_dim + map_branch.out_dim)
        self.landmark = landmark
        self.map = map_branch

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat([self.landmark(obs["landmarks"]), self.map(obs["map"])], dim=-1)


POLICY = "MultiInputPolicy"
"""The SB3 policy the joint network plugs into."""


@dataclass(frozen=True)
class JointNetworkSettings:
    """The joint network's shape (docs/METHOD.md §8; the choice is measured in docs/EXPLORATION.md).

    The defaults train within 3× the landmark task's time per step: one extractor
    shared by actor and critic and the map averaged over 2 × 2 tiles before the
    convolutions.

    Attributes:
        channels: Output channels of the two convolutions.
        kernels: Their kernel sizes (stride 2 each).
        pool: Side of the average pooling applied to the map first (1: none).
        hidden: Width of the two fully connected layers after the join.
        share_features_extractor: One pair of branches for actor and critic
            (False: one each, as the landmark task's separate networks).

    """

    channels: tuple[int, int] = (8, 16)
    kernels: tuple[int, int] = (3, 3)
    pool: int = 2
    hidden: int = 64
    share_features_extractor: bool = True

    def __post_init__(self) -> None:
        for name in ("channels", "kernels"):
            values = tuple(getattr(self, name))
            if len(values) != 2:
                raise ValueError(f"{name} must be two positive integers, got {values!r}")
            for v in values:
                check_positive_int(name, v)
            object.__setattr__(self, name, values)
        check_positive_int("pool", self.pool)
        check_positive_int("hidden", self.hidden)


def joint_policy_kwargs(network: JointNetworkSettings | None = None) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` of the joint network for :data:`POLICY` (default :class:`JointNetworkSettings`)."""
    net = network or JointNetworkSettings()
    return {
        "features_extractor_class": JointFeaturesExtractor,
        "features_extractor_kwargs": {"channels": net.channels, "kernels": net.kernels, "pool": net.pool},
        "share_features_extractor": net.share_features_extractor,
        "net_arch": {"pi": [net.hidden, net.hidden], "vf": [net.hidden, net.hidden]},
        "activation_fn": nn.ReLU,
    }
