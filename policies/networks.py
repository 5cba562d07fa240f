"""Actor-critic networks for SB3: the attention network and the MLP baseline (docs/METHOD.md §5).

Both plug into Stable-Baselines3 through its extension points: PPO-att is an
``ActorCriticPolicy`` subclass whose ``mlp_extractor`` is the attention network
(:func:`policy_class`), PPO-mlp is ``MlpPolicy`` with a scaling features
extractor (:func:`policy_kwargs`); a saved model loads in a fresh process with
plain ``PPO.load``. The attention network infers the number of landmarks from
each batch, so one model serves any landmark count and is invariant to the
order of the landmarks.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from sim import observation as obs_layout

MODELS: tuple[str, ...] = ("ppo-att", "ppo-mlp")


@dataclass(frozen=True)
class InputScaling:
    """How raw observations are scaled before the networks see them.

    Attributes:
        position_scale: Positions are divided by this, metres.
        log_info: Feed log(Y) instead of Y (Y spans 0.5 to ~80 1/m²).
        relative: Give landmark estimates relative to the agent (μ − x) rather
            than absolute; the attention then sees translation-invariant inputs.
        count_scale: The landmark count is divided by this where a network reads
            it (:class:`AttentionNetwork`'s ``count_input``), landmarks; the
            paper's largest count.

    """

    position_scale: float = 10.0
    log_info: bool = True
    relative: bool = True
    count_scale: float = 8.0


def split_landmarks(obs: torch.Tensor, scaling: InputScaling) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Scaled agent features (B, 2), per-landmark features (B, n, 4) = (μ, diag Y), and the mask (B, n).

    The layout is :mod:`sim.observation`'s. Padding slots of a mixed-count batch
    carry information 0, which no real landmark has (information starts positive
    and only grows); the mask (:func:`sim.observation.padding_mask`) is False there.

    Args:
        obs: Observations [x, diag(Y), μ], (B, 2 + 4n).
        scaling: The input scaling.

    """
    agent, info, mean = obs_layout.split(obs)
    mask = obs_layout.padding_mask(info)
    if scaling.relative:
        mean = mean - agent[:, None, :]
    if scaling.log_info:
        info = torch.log(info.clamp_min(1e-6))
    return agent / scaling.position_scale, torch.cat([mean / scaling.position_scale, info], dim=-1), mask


class GroupedLinear(nn.Module):
    """``groups`` independent linear layers applied as one batched matmul.

    The actor and the critic have the same architecture but separate weights;
    stacking them in one grouped layer halves the number of tiny kernels, which
    is what bounds the speed of such small networks on a CPU.

    Args:
        groups: Number of independent layers.
        in_features: Input width.
        out_features: Output width.
        gain: Orthogonal-initialization gain (SB3's √2 for hidden layers).

    """

    def __init__(self, groups: int, in_features: int, out_features: int, gain: float = math.sqrt(2)) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(groups, in_features, out_features))
        self.bias = nn.Parameter(torch.zeros(groups, 1, out_features))
        for g in range(groups):
            nn.init.orthogonal_(self.weight.data[g].T, gain=gain)

    def forward(self, x: torch.Tensor, groups: slice = slice(None)) -> torch.Tensor:
        """Apply to ``x`` of shape (G, M, in_features) -> (G, M, out_features)."""
        return torch.baddbmm(self.bias[groups], x, self.weight[groups])


class AttentionNetwork(nn.Module):
    """The paper's attention network (docs/METHOD.md §5), one copy per group (actor, critic).

    agent x → FC 32 → FC 32 (ReLU) = e_x; each landmark (μ, diag Y) → FC 64 →
    FC 32 (ReLU) = E_l; weights softmax(e_x E_lᵀ / temperature); ReLU of the
    weighted sum of E_l; concat with e_x → FC 64 → FC 64 (ReLU). The landmark
    count is read from each batch, and every landmark goes through the same
    layers, so the output does not depend on the number or order of landmarks.

    The softmax-weighted sum is a mean: it cannot tell three landmarks from six
    copies of them, so neither the actor nor the critic of the paper's network
    knows how many landmarks there are. One landmark count per model makes that
    harmless; a model for many counts must know it, since the count sets the
    horizon and the size of the return (docs/METHOD.md §5). ``count_input``
    adds the number of real (unmasked) landmarks, over ``scaling.count_scale``,
    to the join before the first output layer.

    Args:
        groups: Independent copies (2: actor and critic).
        agent_dim: Width of the agent and landmark embeddings.
        landmark_hidden: Hidden width of the landmark embedding.
        latent_dim: Width of the two output layers.
        temperature: Divisor of the attention logits (the paper's 4).
        scaling: Input scaling.
        count_input: Give the output layers the landmark count (off: the paper's network).

    """

    def __init__(
        self,
        groups: int = 2,
        agent_dim: int = 32,
        landmark_hidden: int = 64,
        latent_dim: int = 64,
        temperature: float = 4.0,
        scaling: InputScaling | None = None,
        count_input: bool = False,
    ) -> None:
        super().__init__()
        self.groups = groups
        self.scaling = scaling or InputScaling()
        self.temperature = temperature
        self.latent_dim = latent_dim
        self.count_input = count_input
        self.agent1 = GroupedLinear(groups, 2, agent_dim)
        self.agent2 = GroupedLinear(groups, agent_dim, agent_dim)
        self.landmark1 = GroupedLinear(groups, 4, landmark_hidden)
        self.landmark2 = GroupedLinear(groups, landmark_hidden, agent_dim)
        self.head1 = GroupedLinear(groups, 2 * agent_dim + int(count_input), latent_dim)
        self.head2 = GroupedLinear(groups, latent_dim, latent_dim)

    def attention(
        self, obs: torch.Tensor, groups: slice = slice(None)
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Agent embeddings (G, B, 32), attention weights (G, B, n), landmark embeddings (G, B, n, 32)."""
        return self._attend(obs, groups)[:3]

    def _attend(
        self, obs: torch.Tensor, groups: slice
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`attention`'s three tensors and the padding mask (B, n) they were computed with."""
        agent, landmarks, mask = split_landmarks(obs, self.scaling)
        batch, n = landmarks.shape[:2]
        g = len(range(self.groups)[groups])
        e_x = torch.relu(self.agent1(agent.expand(g, -1, -1), groups))
        e_x = torch.relu(self.agent2(e_x, groups))
        flat = landmarks.reshape(1, batch * n, 4).expand(g, -1, -1)
        e_l = torch.relu(self.landmark2(torch.relu(self.landmark1(flat, groups)), groups)).reshape(g, batch, n, -1)
        # Broadcast-and-sum, not matmul: B·n products of 32-vectors are far too small for batched GEMMs.
        logits = (e_l * e_x.unsqueeze(-2)).sum(-1) / self.temperature
        logits = logits.masked_fill(~mask, float("-inf"))
        return e_x, torch.softmax(logits, dim=-1), e_l, mask

    def join(self, obs: torch.Tensor, groups: slice = slice(None)) -> torch.Tensor:
        """The first head layer's input (G, B, 64; 65 with ``count_input``): e_x, the attended embedding, the count."""
        e_x, weights, e_l, mask = self._attend(obs, groups)
        joined = [e_x, torch.relu((weights.unsqueeze(-1) * e_l).sum(-2))]
        if self.count_input:
            count = mask.sum(-1, keepdim=True).to(e_x.dtype) / self.scaling.count_scale
            joined.append(count.expand(e_x.shape[0], -1, -1))
        return torch.cat(joined, dim=-1)

    def forward(self, obs: torch.Tensor, groups: slice = slice(None)) -> torch.Tensor:
        """Latents (G, B, latent_dim) of the selected groups."""
        hidden = torch.relu(self.head1(self.join(obs, groups), groups))
        return torch.relu(self.head2(hidden, groups))


class AttentionActorCritic(nn.Module):
    """SB3 ``mlp_extractor`` made of separate attention networks for actor and critic."""

    ACTOR, CRITIC = slice(0, 1), slice(1, 2)

    def __init__(self, **attention: Any) -> None:
        super().__init__()
        self.net = AttentionNetwork(groups=2, **attention)
        self.latent_dim_pi = self.latent_dim_vf = self.net.latent_dim

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        latent = self.net(features)
        return latent[0], latent[1]

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        return self.net(features, self.ACTOR)[0]

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        return self.net(features, self.CRITIC)[0]


class AttentionPolicy(ActorCriticPolicy):
    """PPO-att: SB3's actor-critic policy with the attention networks as its extractor.

    Observations pass through unchanged (``FlattenExtractor``); the attention
    networks of actor and critic produce the 64-unit latents that SB3's linear
    action and value heads read.

    Args:
        *args: As for ``ActorCriticPolicy``.
        attention: Keyword arguments of :class:`AttentionNetwork` (``scaling`` as a dict).
        **kwargs: As for ``ActorCriticPolicy``.

    """

    def __init__(self, *args: Any, attention: dict[str, Any] | None = None, **kwargs: Any) -> None:
        self.attention_kwargs = dict(attention or {})
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        kwargs = dict(self.attention_kwargs)
        kwargs["scaling"] = InputScaling(**kwargs.get("scaling", {}))
        self.mlp_extractor = AttentionActorCritic(**kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["attention"] = self.attention_kwargs
        return data


class ScaledFlattenExtractor(BaseFeaturesExtractor):
    """The MLP baseline's input: the same scaling as the attention network, flattened.

    Its features dimension is fixed by the observation space, so an MLP model
    serves only the landmark count it was trained with.
    """

    def __init__(self, observation_space: gym.spaces.Box, scaling: dict[str, Any] | None = None) -> None:
        super().__init__(observation_space, features_dim=int(observation_space.shape[0]))
        self.scaling = InputScaling(**(scaling or {}))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        agent, landmarks, _ = split_landmarks(obs, self.scaling)
        return torch.cat([agent, landmarks.flatten(1)], dim=-1)


def policy_class(model: str) -> type[ActorCriticPolicy] | str:
    """The SB3 policy for ``"ppo-att"`` (:class:`AttentionPolicy`) or ``"ppo-mlp"`` (``"MlpPolicy"``)."""
    if model == "ppo-att":
        return AttentionPolicy
    if model == "ppo-mlp":
        return "MlpPolicy"
    raise ValueError(f"model must be one of {MODELS}, got {model!r}")


def policy_kwargs(model: str, scaling: InputScaling | None = None, count_input: bool = False) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` for ``"ppo-att"`` or ``"ppo-mlp"`` (docs/METHOD.md §5).

    PPO-att: separate attention networks for actor and critic, each ending in
    the 64-unit latent, then SB3's linear action and value heads. PPO-mlp:
    separate [512, 256] tanh MLPs over the same scaled inputs.

    Args:
        model: ``"ppo-att"`` or ``"ppo-mlp"``.
        scaling: Input scaling (default :class:`InputScaling`).
        count_input: PPO-att's networks read the landmark count
            (:class:`AttentionNetwork`); for models of several counts.

    Raises:
        ValueError: For another model, or ``count_input`` with PPO-mlp (one count per model).

    """
    scale = asdict(scaling or InputScaling())
    if model == "ppo-att":
        return {"attention": {"scaling": scale, "count_input": True} if count_input else {"scaling": scale}}
    if count_input and model == "ppo-mlp":
        raise ValueError("count_input is for ppo-att: a PPO-mlp model serves one landmark count")
    if model == "ppo-mlp":
        return {
            "features_extractor_class": ScaledFlattenExtractor,
            "features_extractor_kwargs": {"scaling": scale},
            "net_arch": {"pi": [512, 256], "vf": [512, 256]},
            "activation_fn": nn.Tanh,
        }
    raise ValueError(f"model must be one of {MODELS}, got {model!r}")
