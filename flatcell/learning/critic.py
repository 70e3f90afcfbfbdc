"""The critic Q(S, a) of paper §3.3.

S = [I_seg, I_grasp*, I_mask] goes through a trunk like the AN's (`MaskFusedTrunk`), flattened to
128 features; the action a = [x_l, y_l, x_r, y_r] (normalised like the AN's output) through a
fully connected layer to 128; the two are concatenated and reduced 128 → 64 → 1 (the authors'
code). Each operation is its own decision: Q regresses the operation's observed reward, no
bootstrapping.

An ensemble of critics (`CriticEnsemble`) guards the actor against actions where one critic is
wrong: the actor and the critic-chosen decision use the ensemble's minimum.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import cast

import torch
from torch import nn

from flatcell.learning.data import offsets_to_points
from flatcell.learning.networks import Fusion, MaskFusedTrunk


@dataclass(frozen=True)
class CriticConfig:
    image_size: int = 64
    # Narrower than the AN and gated, not attended: four critics' passes per training step
    # must fit this CPU (the AN's trunk is the `widths=(32, 64, 128, 256)`, `attention` option).
    widths: tuple[int, ...] = (16, 32, 64, 128)
    fusion: Fusion = "gating"
    members: int = 2
    # Beyond the paper: also draw the action into the image, a soft disc at each point as two
    # more input channels of the trunk, so the convolutions see *where* the pads press (the
    # 4-vector alone must be related to the image through the fully connected layers). The
    # discs are differentiable in the action, so the actor's gradient still flows.
    action_maps: bool = False

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> CriticConfig:
        return cls(**{**d, "widths": tuple(d["widths"])})


def action_blobs(action: torch.Tensor, size: int, sigma_px: float = 2.0) -> torch.Tensor:
    """(B, 4) normalised actions → (B, 2, S, S): a Gaussian bump at the left and the right
    point, in network pixels (`Crop.to_net` of the points)."""
    dx, dy = offsets_to_points(action, size)
    return torch.exp(-(dx ** 2 + dy ** 2) / (2 * sigma_px ** 2))


class Critic(nn.Module):
    def __init__(self, image_size: int = 64, widths: tuple[int, ...] = (16, 32, 64, 128),
                 fusion: Fusion = "gating", action_maps: bool = False) -> None:
        super().__init__()
        self.image_size, self.action_maps = image_size, action_maps
        self.trunk = MaskFusedTrunk(in_channels=4 if action_maps else 2, widths=widths,
                                    fusion=fusion)
        side = image_size // 2 ** len(widths)
        self.state = nn.Sequential(nn.Flatten(), nn.Linear(widths[-1] * side * side, 128),
                                   nn.ReLU(inplace=True))
        self.action = nn.Sequential(nn.Linear(4, 128), nn.ReLU(inplace=True))
        self.head = nn.Sequential(nn.Linear(256, 128), nn.ReLU(inplace=True), nn.Linear(128, 64),
                                  nn.ReLU(inplace=True), nn.Linear(64, 1))

    def features(self, seg: torch.Tensor, grasp: torch.Tensor, mask: torch.Tensor,
                 action: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 1, H, W) each → (B, 128): the state's part, computed once for many actions
        (with ``action_maps`` the action is part of it: give it)."""
        if self.action_maps:
            assert action is not None
            grasp = torch.cat([grasp, action_blobs(action, self.image_size)], dim=1)
        return self.state(self.trunk.features(seg, grasp, mask))

    def score(self, features: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """(B, 128) features and (B, 4) actions → (B,) Q values."""
        return self.head(torch.cat([features, self.action(action)], dim=1))[:, 0]

    def forward(self, seg: torch.Tensor, grasp: torch.Tensor, mask: torch.Tensor,
                action: torch.Tensor) -> torch.Tensor:
        return self.score(self.features(seg, grasp, mask, action), action)


class CriticEnsemble(nn.Module):
    """K critics, each initialised apart; ``forward`` gives (K, B)."""

    def __init__(self, cfg: CriticConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.members = nn.ModuleList(Critic(cfg.image_size, cfg.widths, cfg.fusion,
                                            cfg.action_maps) for _ in range(cfg.members))

    @property
    def critics(self) -> list[Critic]:
        return [cast(Critic, m) for m in self.members]

    def forward(self, seg: torch.Tensor, grasp: torch.Tensor, mask: torch.Tensor,
                action: torch.Tensor) -> torch.Tensor:
        return torch.stack([c(seg, grasp, mask, action) for c in self.critics])

    def pessimistic(self, seg: torch.Tensor, grasp: torch.Tensor, mask: torch.Tensor,
                    action: torch.Tensor) -> torch.Tensor:
        """(B,): the members' minimum, what the actor raises and the critic decision ranks."""
        return self(seg, grasp, mask, action).min(0).values

    @torch.no_grad()
    def rank_actions(self, seg: torch.Tensor, grasp: torch.Tensor, mask: torch.Tensor,
                     actions: torch.Tensor) -> torch.Tensor:
        """One state (1, 1, H, W) each, N candidate actions (N, 4) → (N,) pessimistic Q; the
        trunk runs once per member, not once per action (with ``action_maps``, once per
        action: the action is drawn into its input)."""
        if self.cfg.action_maps:
            n = len(actions)
            return self.pessimistic(seg.expand(n, -1, -1, -1), grasp.expand(n, -1, -1, -1),
                                    mask.expand(n, -1, -1, -1), actions)
        out = []
        for c in self.critics:
            f = c.features(seg, grasp, mask).expand(len(actions), -1)
            out.append(c.score(f, actions))
        return torch.stack(out).min(0).values


def load_critic(blob: dict, device: str = "cpu") -> CriticEnsemble | None:
    """The critic ensemble a checkpoint's blob carries (RL policies), else None."""
    if "critic" not in blob:
        return None
    critic = CriticEnsemble(CriticConfig.from_dict(blob["critic_config"]))
    critic.load_state_dict({k: v.float() for k, v in blob["critic"].items()})
    return critic.eval().to(device)
