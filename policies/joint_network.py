"""The joint exploration network (paper Sec. III-D, docs/METHOD.md §8) as an SB3 features extractor.

Two branches, joined before two fully connected layers:

- landmarks: the attention network of :class:`policies.networks.AttentionNetwork`
  without its last fully connected layer (agent and landmark embeddings, attention,
  then one FC 64, ReLU);
- map: the 2-channel image (ξ, Ȳ) through two convolutions (ReLU) and a flatten;
  optionally (``centre_on_agent``) shifted after the pooling so that the agent is at
  the image's centre (an egocentric map, :func:`centre_on_agent`).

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
from sim.observation import AGENT_DIM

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
        return torch.relu(self.net.head1(self.net.join(obs)))[0]


OUTSIDE_TILE = (0.0, 1.0)
"""What a tile outside the area reads in the agent-centred map, per channel (ξ, Ȳ).

ξ = 0: it is not in view; Ȳ at its top value 1 (a tile seen fully at every step): there
is nothing to gain there, since tiles outside the area do not exist and leaving the area
gains nothing (docs/EXPLORATION.md, *The environment*)."""


def centre_on_agent(image: torch.Tensor, agent: torch.Tensor, cell: float) -> torch.Tensor:
    """The (B, C, H, W) map ``image`` shifted so the agent's pixel lands at (H // 2, W // 2).

    An integer shift by whole pixels of side ``cell`` metres (one gather, no
    interpolation): output pixel (i, j) is the input pixel (row + i − H // 2,
    col + j − W // 2), where (row, col) = ⌊(y, x) / cell⌋ is the agent's pixel (rows ↔ y,
    columns ↔ x, as :func:`sim.exploration.map_image`). The canvas keeps the input's
    size, so pixels more than half the map away from the agent fall off, and the places
    outside the area read :data:`OUTSIDE_TILE`. ``agent`` is (B, 2) positions (x, y) in
    metres.
    """
    b, c, h, w = image.shape
    at = torch.floor(agent / cell).long()
    rows = at[:, 1:2] - h // 2 + torch.arange(h, device=image.device)  # (B, H)
    cols = at[:, 0:1] - w // 2 + torch.arange(w, device=image.device)  # (B, W)
    inside = ((rows >= 0) & (rows < h))[:, :, None] & ((cols >= 0) & (cols < w))[:, None, :]
    index = rows.clamp(0, h - 1)[:, :, None] * w + cols.clamp(0, w - 1)[:, None, :]
    flat = image.reshape(b, c, h * w).gather(2, index.reshape(b, 1, h * w).expand(b, c, h * w))
    outside = torch.tensor(OUTSIDE_TILE[:c], dtype=image.dtype, device=image.device)[None, :, None, None]
    return torch.where(inside[:, None], flat.reshape(b, c, h, w), outside)


class MapBranch(nn.Module):
    """Two convolutions (ReLU) and a flatten over the (B, 2, H, W) map image.

    With ``centre_tile`` (the tile side in metres) the pooled image is centred on the
    agent's pooled pixel (:func:`centre_on_agent`, shifts by whole pooled pixels: the
    gather over the pooled image costs a quarter of one over the tiles at pool 2)
    before the convolutions; ``forward`` then needs the agent's positions. With an odd
    pooled side (15 at 30 tiles and pool 2) the agent's pixel is the exact centre.
    """

    def __init__(
        self,
        side: int,
        channels: tuple[int, int] = (8, 16),
        kernels: tuple[int, int] = (4, 3),
        pool: int = 1,
        centre_tile: float | None = None,
    ) -> None:
        super().__init__()
        self.side = side
        self.centre_tile = centre_tile
        self.pool = pool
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

    def forward(self, flat: torch.Tensor, agent: torch.Tensor | None = None) -> torch.Tensor:
        image = unflatten_map(flat, (self.side, self.side))
        if self.centre_tile is not None:
            if agent is None:
                raise ValueError("an agent-centred map branch needs the agent's positions")
            head = 1 if self.pool > 1 else 0
            pooled = self.cnn[:head](image)
            return self.cnn[head:](centre_on_agent(pooled, agent, self.centre_tile * self.pool))
        return self.cnn(image)


class JointFeaturesExtractor(BaseFeaturesExtractor):
    """Landmark attention features (64) concatenated with the flattened map convolutions.

    Args:
        observation_space: ``Dict(landmarks=Box(2 + 4n), map=Box(2 · H · W))``, and
            ``time=Box(1)`` with the environment's ``time_input``.
        scaling: :class:`policies.networks.InputScaling` fields of the landmark branch.
        channels: Output channels of the two convolutions.
        kernels: Their kernel sizes (stride 2 each).
        attention: Further :class:`AttentionNetwork` arguments.
        pool: Side of the average pooling of the map before the convolutions.
        centre_tile: Tile side in metres to centre the pooled map on the agent (its
            position is the landmark observation's first two entries) before the
            convolutions; None: the map as observed.

    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        scaling: dict[str, Any] | None = None,
        channels: tuple[int, int] = (8, 16),
        kernels: tuple[int, int] = (4, 3),
        attention: dict[str, Any] | None = None,
        pool: int = 1,
        centre_tile: float | None = None,
    ) -> None:
        keys = set(observation_space.spaces) if isinstance(observation_space, spaces.Dict) else set()
        if keys not in ({"landmarks", "map"}, {"landmarks", "map", "time"}):
            raise ValueError(
                "need a Dict observation space with keys landmarks and map (and optionally time), "
                f"got {observation_space}"
            )
        side = map_side(observation_space["map"])
        landmark = LandmarkBranch(InputScaling(**{**JOINT_SCALING, **(scaling or {})}), **(attention or {}))
        map_branch = MapBranch(side, tuple(channels), tuple(kernels), pool, centre_tile)
        self.has_time = "time" in keys
        super().__init__(observation_space, features_dim=landmark.out_dim + map_branch.out_dim + int(self.has_time))
        self.landmark = landmark
        self.map = map_branch

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        agent = obs["landmarks"][:, :AGENT_DIM]
        parts = [self.landmark(obs["landmarks"]), self.map(obs["map"], agent)]
        if self.has_time:
            # The share of the episode left joins the features as it is (already in [0, 1]).
            parts.append(obs["time"])
        return torch.cat(parts, dim=-1)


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
        centre_on_agent: Shift the pooled map so the agent's pooled pixel is at its
            centre before the convolutions (an egocentric map of the same size,
            places outside the area reading :data:`OUTSIDE_TILE`); the same network
            plus one gather over the pooled image.

    """

    channels: tuple[int, int] = (8, 16)
    kernels: tuple[int, int] = (3, 3)
    pool: int = 2
    hidden: int = 64
    share_features_extractor: bool = True
    centre_on_agent: bool = False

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
        if not isinstance(self.centre_on_agent, bool):
            raise ValueError(f"centre_on_agent must be True or False, got {self.centre_on_agent!r}")


def joint_policy_kwargs(network: JointNetworkSettings | None = None, tile: float = 1.0) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` of the joint network for :data:`POLICY` (default :class:`JointNetworkSettings`).

    ``tile`` is the task's tile side in metres, which an agent-centred map needs to
    find the agent's tile.
    """
    net = network or JointNetworkSettings()
    extractor: dict[str, Any] = {"channels": net.channels, "kernels": net.kernels, "pool": net.pool}
    if net.centre_on_agent:
        extractor["centre_tile"] = float(tile)
    return {
        "features_extractor_class": JointFeaturesExtractor,
        "features_extractor_kwargs": extractor,
        "share_features_extractor": net.share_features_extractor,
        "net_arch": {"pi": [net.hidden, net.hidden], "vf": [net.hidden, net.hidden]},
        "activation_fn": nn.ReLU,
    }
