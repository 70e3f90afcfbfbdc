"""Joint reinforcement learning of paper §3.3: the critic, then actor and critic together.

One round, on fixed data (tuples of `collect` jobs, `flatcell.learning.rl_data`):

1. Critic pre-training (round 1 only): the critic ensemble regresses the observed reward R of
   the exploration tuples, PN and AN frozen.
2. Joint training on the exploitation tuples. Each iteration:
   - the critic keeps fitting R, on the round's tuples (exploration ones too: they are what
     tells the critic about actions the policy does not take, exactly where the actor will
     look);
   - the actor (the AN, and the PN's decoder when ``pn_lr`` > 0; the encoder stays frozen)
     minimises ``imitation − α · Q(S, AN(S)) / mean|Q|`` — TD3+BC. The imitation term is the
     squared distance, in candidate spacings, from the AN's pair to the pair the parent policy
     executed in that state (the exploitation tuples are the parent's own decisions, so the
     anchor is "what it was taught" as the parent does it). Dividing Q by its batch mean
     magnitude (detached) makes α a trade-off that does not drift with Q's scale. The critic's
     value for the actor is the ensemble's minimum: an action only one member likes does not
     pay. The PN's map is held near the parent's by ``pn_anchor`` · MSE.

The critic's state S uses the parent's PN map (the data are seen through the policy that
collected them); the actor sees its own PN's map. Curves are per iteration: network ``critic``
(loss, mean Q of the data's actions, the batch's mean reward; pre-training then joint, one
line, so the jump when joint training starts shows), ``actor`` (loss, imitation, Q of the
actor's action) and, per epoch, ``critic_val`` (held-out MSE and the rank correlation of Q
with R).
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from flatcell.learning.critic import CriticConfig, CriticEnsemble
from flatcell.learning.data import flip_images, flip_points, offsets_to_points
from flatcell.learning.losses import proposal_loss
from flatcell.learning.networks import ActionNet, ProposalNet
from flatcell.learning.rl_data import Tuples, state_groups

Curves = dict[str, dict[str, list[float]]]
Progress = Callable[[str, int, int, dict[str, float]], None]


def spacing_unit(spacing_px: int, crop_side: int) -> float:
    """One candidate spacing in the networks' normalised coordinates: the grid's spacing (source
    px) over the side of the crop the networks see (source px; the whole image's without a
    crop). A crop grown around a larger cloth is wider: there the true unit is a little
    smaller."""
    if spacing_px <= 0 or crop_side < spacing_px:
        raise ValueError(f"a {spacing_px} px candidate spacing in a {crop_side} px crop")
    return spacing_px / crop_side


@dataclass(frozen=True, kw_only=True)
class RLConfig:
    """A round's settings. An rl job sets every field it shares with its params
    (flatcell.jobs.params.RLParams, whose defaults are the job's); the defaults here serve
    direct callers (tests, benches)."""

    # The actor's imitation term is measured in candidate spacings: `spacing_unit` of the
    # parent's crop and the deployment's grid (worker/rl.py), always given.
    spacing_unit: float
    critic: CriticConfig = field(default_factory=CriticConfig)
    pretrain_epochs: int = 30  # 0: start joint training at once (round 2)
    joint_epochs: int = 10
    critic_lr: float = 1e-3
    joint_critic_lr: float = 3e-4
    actor_lr: float = 1e-4
    pn_lr: float = 1e-5  # the PN's decoder; 0 keeps the PN frozen
    batch: int = 32
    alpha: float = 1.0  # TD3+BC's α: the weight of the normalised Q against the imitation term
    pn_anchor: float = 1.0
    # The actor's imitation target (rl_data.with_anchors): the parent's pair, or the best pair
    # tried from the state when it beat the parent's by ``anchor_margin`` of reward.
    anchor: str = "best"
    anchor_margin: float = 0.05
    # The PN decoder also learns the anchor as imitation learning taught it (Dice + BCE on
    # discs of ``grasp_radius`` network px at the anchor's points), with this weight; 0: off.
    pn_imitation: float = 0.0
    grasp_radius: int = 2
    critic_pool: str = "all"  # what the critic fits during joint training: all | exploitation
    val_fraction: float = 0.1
    augment: bool = True
    seed: int = 0
    threads: int = 2
    device: str = "cpu"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.spacing_unit) and self.spacing_unit > 0):
            raise ValueError(f"spacing_unit must be a positive length, not {self.spacing_unit}")

    def as_dict(self) -> dict:
        return {**asdict(self), "critic": self.critic.as_dict()}

    @classmethod
    def from_dict(cls, d: dict) -> RLConfig:
        return cls(**{**d, "critic": CriticConfig.from_dict(d["critic"])})


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Rank correlation (ties share their mean rank); nan for fewer than 3 points."""
    if len(x) < 3:
        return float("nan")

    def ranks(v: np.ndarray) -> np.ndarray:
        order = np.argsort(v, kind="mergesort")
        r = np.empty(len(v))
        r[order] = np.arange(len(v))
        _, inv, counts = np.unique(v, return_inverse=True, return_counts=True)
        sums = np.bincount(inv, weights=r)
        return (sums / counts)[inv]

    rx, ry = ranks(np.asarray(x, float)), ranks(np.asarray(y, float))
    if rx.std() == 0 or ry.std() == 0:
        return float("nan")
    return float(np.corrcoef(rx, ry)[0, 1])


@torch.no_grad()
def fill_grasp(pn: ProposalNet, data: Tuples, device: str = "cpu", batch: int = 64) -> Tuples:
    """I_grasp* of ``pn`` for every tuple's state."""
    pn.eval()
    seg, cand = torch.from_numpy(data.seg), torch.from_numpy(data.candidates)
    maps = [pn(seg[i:i + batch].to(device), cand[i:i + batch].to(device)).cpu()
            for i in range(0, len(data), batch)]
    data.grasp = torch.cat(maps).numpy()
    return data


def _flip(b: dict[str, torch.Tensor], gen: torch.Generator) -> dict[str, torch.Tensor]:
    """The same random flips on a batch's images and its actions (left ↔ right under a
    horizontal flip, so the left point stays the left arm's)."""
    n = len(b["reward"])
    h, v = torch.rand(n, generator=gen) < 0.5, torch.rand(n, generator=gen) < 0.5
    out = dict(b)
    for k in ("seg", "candidates", "mask", "grasp"):
        out[k] = flip_images(b[k], h, v)
    for k in ("action", "policy_action", "anchor"):
        if k in b:
            out[k] = flip_points(b[k], h, v)
    return out


class _Sampler:
    def __init__(self, data: dict[str, torch.Tensor], batch: int, seed: int, augment: bool):
        self.data, self.batch, self.augment = data, batch, augment
        self.n = len(data["reward"])
        self.rng = np.random.default_rng(seed)
        self.gen = torch.Generator().manual_seed(seed)

    def epoch(self) -> list[dict[str, torch.Tensor]]:
        order = self.rng.permutation(self.n)
        return [self.one(order[i:i + self.batch]) for i in range(0, self.n, self.batch)]

    def draw(self) -> dict[str, torch.Tensor]:
        return self.one(self.rng.choice(self.n, size=min(self.batch, self.n), replace=False))

    def one(self, idx: np.ndarray) -> dict[str, torch.Tensor]:
        b = {k: v[idx] for k, v in self.data.items()}
        return _flip(b, self.gen) if self.augment else b


def critic_step(critic: CriticEnsemble, opt: torch.optim.Optimizer,
                b: dict[str, torch.Tensor]) -> dict[str, float]:
    """One regression step of every member on R; the batch's loss, mean Q and mean reward."""
    critic.train()
    q = critic(b["seg"], b["grasp"], b["mask"], b["action"])  # (K, B)
    loss = F.mse_loss(q, b["reward"].expand_as(q))
    opt.zero_grad()
    loss.backward()
    opt.step()
    return {"critic_loss": float(loss.detach()), "mean_q": float(q.detach().mean()),
            "batch_reward": float(b["reward"].mean())}


def anchor_discs(anchor: torch.Tensor, size: int, radius: int) -> torch.Tensor:
    """(B, 1, S, S) {0, 1}: a disc at each of the anchor's two points, as the PN's targets
    (`flatcell.vision.maps.grasp_map`, here on the batch's flipped points)."""
    dx, dy = offsets_to_points(anchor, size, rounded=True)
    return ((dx ** 2 + dy ** 2) <= radius ** 2).any(1, keepdim=True).to(anchor.dtype)


def actor_loss(pn: ProposalNet, an: ActionNet, critic: CriticEnsemble,
               b: dict[str, torch.Tensor], cfg: RLConfig) -> tuple[torch.Tensor, dict[str, float]]:
    """TD3+BC: imitation of the anchor (in candidate spacings²) − α · Q(S, AN(S)) / mean|Q|,
    plus the PN's terms: its map held near the parent's, and the anchor's discs learnt."""
    grasp = pn(b["seg"], b["candidates"]) if cfg.pn_lr > 0 else b["grasp"]
    a = an(b["seg"], grasp, b["mask"])
    q = critic.pessimistic(b["seg"], b["grasp"], b["mask"], a)
    lam = cfg.alpha / q.abs().mean().detach().clamp_min(1e-3)
    target = b.get("anchor", b["policy_action"])
    imitation = ((a - target) ** 2).sum(1).mean() / cfg.spacing_unit ** 2
    loss = imitation - lam * q.mean()
    anchor = F.mse_loss(grasp, b["grasp"]) if cfg.pn_lr > 0 else torch.zeros(())
    pn_il = torch.zeros(())
    if cfg.pn_lr > 0 and cfg.pn_imitation > 0:
        discs = anchor_discs(target, grasp.shape[-1], cfg.grasp_radius)
        pn_il = proposal_loss(grasp.clamp(1e-6, 1 - 1e-6), discs)
    loss = loss + cfg.pn_anchor * anchor + cfg.pn_imitation * pn_il
    return loss, {"actor_loss": float(loss.detach()), "imitation": float(imitation.detach()),
                  "q_actor": float(q.detach().mean()), "pn_anchor": float(anchor.detach()),
                  "pn_imitation": float(pn_il.detach())}


def actor_parameters(pn: ProposalNet, an: ActionNet, cfg: RLConfig) -> list[dict]:
    groups = [{"params": list(an.parameters()), "lr": cfg.actor_lr}]
    if cfg.pn_lr > 0:
        groups.append({"params": pn.decoder_parameters(), "lr": cfg.pn_lr})
    return groups


def within_state(q: np.ndarray, r: np.ndarray, state_ids: np.ndarray) -> dict[str, float]:
    """How well Q ranks the actions of one state (what a decision among pairs needs), over
    the states tried with several actions: the mean rank correlation of Q with R, and the
    mean reward given up by taking Q's best action instead of the best tried (regret)."""
    rhos, regrets = [], []
    for idx in state_groups(state_ids):
        if len(idx) < 2:
            continue
        regrets.append(float(r[idx].max() - r[idx[np.argmax(q[idx])]]))
        rho = spearman(q[idx], r[idx])
        if np.isfinite(rho):
            rhos.append(rho)
    nan = float("nan")
    return {"val_within_spearman": float(np.mean(rhos)) if rhos else nan,
            "val_regret": float(np.mean(regrets)) if regrets else nan}


@torch.no_grad()
def evaluate_critic(critic: CriticEnsemble, val: Tuples, device: str = "cpu",
                    batch: int = 128) -> dict[str, float]:
    """Held-out MSE of the ensemble's mean, its rank correlation with the observed R, and
    its ranking within states (`within_state`)."""
    if len(val) == 0:
        return {"val_mse": float("nan"), "val_spearman": float("nan")}
    critic.eval()
    t = val.tensors(device)
    q = torch.cat([critic(t["seg"][i:i + batch], t["grasp"][i:i + batch],
                          t["mask"][i:i + batch], t["action"][i:i + batch]).mean(0)
                   for i in range(0, len(val), batch)]).cpu().numpy()
    return {"val_mse": float(np.mean((q - val.reward) ** 2)),
            "val_spearman": spearman(q, val.reward),
            **within_state(q, val.reward, val.state_ids)}


@dataclass
class RoundResult:
    pn: ProposalNet
    an: ActionNet
    critic: CriticEnsemble
    curves: Curves
    seconds: dict[str, float]
    figures: dict[str, float | int | None]


def _log(curves: Curves, net: str, metrics: dict[str, float]) -> None:
    for k, v in metrics.items():
        curves.setdefault(net, {}).setdefault(k, []).append(v)


def run_round(pn: ProposalNet, an: ActionNet, critic: CriticEnsemble | None, data: Tuples,
              val: Tuples, cfg: RLConfig, progress: Progress | None = None,
              on_pretrained: Callable[[CriticEnsemble], None] | None = None,
              tick: Callable[[], None] = lambda: None) -> RoundResult:
    """Pre-train the critic (when ``cfg.pretrain_epochs``), then train jointly. ``data`` and
    ``val`` carry the parent's PN maps (`fill_grasp`). A given ``critic`` (round 2: round 1's)
    starts from its weights; the inputs are not modified. ``tick`` runs before every iteration
    (a cancel check)."""
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    dev = cfg.device
    pn, an = copy.deepcopy(pn).to(dev), copy.deepcopy(an).to(dev)
    if critic is None:  # a new critic starts at the data's mean reward, not at 0
        critic = CriticEnsemble(cfg.critic)
        for member in critic.critics:
            last = member.head[-1]
            assert isinstance(last, nn.Linear)
            nn.init.constant_(last.bias, float(data.reward.mean()))
    else:
        critic = copy.deepcopy(critic)
    critic = critic.to(dev)
    for p in pn.parameters():
        p.requires_grad_(False)
    if cfg.pn_lr > 0:
        for p in pn.decoder_parameters():
            p.requires_grad_(True)
    explore = data.subset(np.nonzero(data.explored)[0])
    exploit = data.subset(np.nonzero(~data.explored)[0])
    if len(exploit) == 0:
        raise ValueError("no exploitation tuples: joint training needs the policy's own actions")
    curves: Curves = {}
    total = cfg.pretrain_epochs + cfg.joint_epochs

    def validate(epoch: int, phase: str) -> dict[str, float]:
        m = evaluate_critic(critic, val, dev)
        _log(curves, "critic_val", m)
        if progress:
            progress(phase, epoch, total, m)
        return m

    t0 = time.perf_counter()
    pre_val: dict[str, float] = {}
    if cfg.pretrain_epochs:
        if len(explore) == 0:
            raise ValueError("no exploration tuples to pre-train the critic on "
                             "(collect with explore_fraction > 0, or skip pre-training)")
        opt = torch.optim.Adam(critic.parameters(), lr=cfg.critic_lr)
        sampler = _Sampler(explore.tensors(dev), cfg.batch, cfg.seed, cfg.augment)
        for epoch in range(1, cfg.pretrain_epochs + 1):
            for b in sampler.epoch():
                tick()
                _log(curves, "critic", critic_step(critic, opt, b))
            pre_val = validate(epoch, "critic")
        if on_pretrained:
            on_pretrained(critic)
    t1 = time.perf_counter()
    copt = torch.optim.Adam(critic.parameters(), lr=cfg.joint_critic_lr)
    aopt = torch.optim.Adam(actor_parameters(pn, an, cfg))
    pool = data if cfg.critic_pool == "all" else exploit
    critic_sampler = _Sampler(pool.tensors(dev), cfg.batch, cfg.seed + 1, cfg.augment)
    actor_sampler = _Sampler(exploit.tensors(dev), cfg.batch, cfg.seed + 2, cfg.augment)
    joint_val: dict[str, float] = {}
    for epoch in range(1, cfg.joint_epochs + 1):
        for b in actor_sampler.epoch():
            tick()
            _log(curves, "critic", critic_step(critic, copt, critic_sampler.draw()))
            critic.eval()
            an.train()
            loss, metrics = actor_loss(pn, an, critic, b, cfg)
            aopt.zero_grad()
            loss.backward()
            aopt.step()
            _log(curves, "actor", metrics)
        an.eval()
        joint_val = validate(cfg.pretrain_epochs + epoch, "joint")
    t2 = time.perf_counter()
    pn.eval()
    an.eval()
    critic.eval()
    seconds = {"pretrain": round(t1 - t0, 1), "joint": round(t2 - t1, 1)}
    finite = lambda v: None if v is None or not np.isfinite(v) else round(float(v), 4)  # noqa: E731
    figures: dict[str, float | int | None] = {
        "pretrain_val_spearman": finite(pre_val.get("val_spearman")),
        "val_spearman": finite(joint_val.get("val_spearman")),
        "val_mse": finite(joint_val.get("val_mse")),
        "val_within_spearman": finite(joint_val.get("val_within_spearman")),
        "val_regret": finite(joint_val.get("val_regret")),
        "train_tuples": len(data), "val_tuples": len(val),
        "pretrain_iterations": len(curves.get("critic", {}).get("critic_loss", []))
        - len(curves.get("actor", {}).get("actor_loss", [])),
        "joint_iterations": len(curves.get("actor", {}).get("actor_loss", []))}
    return RoundResult(pn, an, critic, curves, seconds, figures)
