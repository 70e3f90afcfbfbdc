"""The `rl` job: one round of joint RL from a parent policy and the tuples of collect jobs.

Round 1 starts from an imitation policy (no critic): the critic is pre-trained on the
exploration tuples, then joint training. Round 2 starts from round 1's policy, whose checkpoint
carries its critic: the critic continues from there and pre-training is skipped (unless asked
for). The result is registered as learned/NAME@VERSION, its config naming the parent.

Resumable: a round's slow, deterministic first phase (critic pre-training) is saved beside the
checkpoints when it ends; a worker that takes the job over skips it.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from sqlalchemy import update

from flatcell.db.models import Job
from flatcell.errors import InvalidInput
from flatcell.jobs.params import ROUND1_PRETRAIN_EPOCHS, RLParams
from flatcell.jobs.queue import set_progress
from flatcell.learning import CHECKPOINT_FORMAT
from flatcell.learning.critic import CriticConfig, CriticEnsemble, load_critic
from flatcell.learning.rl import RLConfig, fill_grasp, run_round, spacing_unit
from flatcell.learning.rl_data import (
    anchored_share,
    build_tuples,
    split_by_trial,
    with_anchors,
)
from flatcell.learning.train import TrainConfig, checkpoint_blob, load_checkpoint
from flatcell.policies.registry import checkpoint_file, learned_policy, register_trained
from worker.context import JobContext


def rl_config(p: RLParams, *, pretrain_epochs: int, train_cfg: TrainConfig,
              spacing_px: int, image_side: int) -> RLConfig:
    """The round's settings: every field RLConfig shares with the params is the params';
    the critic sees the parent's input size; the imitation term's unit is one candidate
    spacing of the deployment's grid in the parent's crop (the whole image without one)."""
    return RLConfig(**{**p.shared_with(RLConfig), "pretrain_epochs": pretrain_epochs},
                    critic=CriticConfig(image_size=train_cfg.image_size, members=p.critics,
                                        action_maps=p.critic_action_maps),
                    spacing_unit=spacing_unit(spacing_px, train_cfg.crop_side or image_side))


def save_rl_checkpoint(path: Path, pn: torch.nn.Module, an: torch.nn.Module,
                       critic: CriticEnsemble, train_config: dict, rl: RLConfig,
                       policy: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"pn": pn.state_dict(), "an": an.state_dict(), "critic": critic.state_dict(),
                "critic_config": critic.cfg.as_dict(), "config": train_config,
                "rl": rl.as_dict(), "policy": policy, "format": CHECKPOINT_FORMAT}, path)


def run_rl(ctx: JobContext, job: Job, p: RLParams) -> dict:
    with ctx.db.session() as s:
        parent = learned_policy(s, p.parent)
        if parent is None:
            raise InvalidInput(f"unknown parent policy {p.parent!r}")
        parent_ckpt = checkpoint_file(ctx.store, parent)
        blob = checkpoint_blob(parent_ckpt, name=p.parent)
        pn, an, train_cfg, _ = load_checkpoint(blob)
        critic = load_critic(blob)
        if critic is not None and critic.cfg.action_maps != p.critic_action_maps:
            critic = None  # a critic of another kind: this round trains its own
        pretrain = p.pretrain_epochs
        if pretrain is None:
            pretrain = 0 if critic is not None else ROUND1_PRETRAIN_EPOCHS
        cfg = rl_config(p, pretrain_epochs=pretrain, train_cfg=train_cfg,
                        spacing_px=ctx.settings.candidate_spacing_px,
                        image_side=ctx.settings.image_size)
        if critic is not None and critic.cfg.members != cfg.critic.members:
            cfg = replace(cfg, critic=critic.cfg)  # the parent's ensemble
        data, stats = build_tuples(s, ctx.store, ctx.settings, p.collect_jobs,
                                   image_size=train_cfg.image_size,
                                   crop_side=train_cfg.crop_side, norm=train_cfg.input_norm)
    with ctx.db.session(write=True) as s:
        set_progress(s, job.id, 0, cfg.pretrain_epochs + cfg.joint_epochs)
    fill_grasp(pn, data)
    with_anchors(data, cfg.anchor, cfg.anchor_margin)
    train, val = split_by_trial(data, cfg.val_fraction, cfg.seed)
    phase_file = ctx.store.path(f"checkpoints/rl-job-{job.id}-pretrained.pt")
    if phase_file.exists():  # taken over after pre-training: continue from its critic
        critic = load_critic(checkpoint_blob(phase_file, policy=False))
        cfg = replace(cfg, pretrain_epochs=0)
    done = 0

    def progress(phase: str, epoch: int, total: int, metrics: dict[str, float]) -> None:
        nonlocal done
        ctx.between()  # the cell is idle while training: executed labels may run now
        done += 1
        ctx.view("show_status", job_id=job.id, kind=f"rl · {phase} epoch {epoch}/{total}",
                 policy=p.parent)
        latest = {"phase": phase, "epoch": epoch, "epochs": total,
                  **{k: round(float(v), 6) for k, v in metrics.items() if np.isfinite(v)}}
        with ctx.db.session(write=True) as s:
            set_progress(s, job.id, done)
            # the latest epoch's figures for the event stream (the final result replaces them)
            s.execute(update(Job).where(Job.id == job.id).values(result={"latest": latest}))

    def pretrained(c: CriticEnsemble) -> None:
        phase_file.parent.mkdir(parents=True, exist_ok=True)
        torch.save({"critic": c.state_dict(), "critic_config": c.cfg.as_dict()}, phase_file)

    result = run_round(pn, an, critic, train, val, cfg, progress, on_pretrained=pretrained,
                       tick=ctx.between)  # a cancel or an executed label: within one iteration
    options = {"decision": p.decision, "avoid_repeats": True, "tta": False}
    config = {**blob["config"], "parent": p.parent, "critic": True}
    summary = {"parent": p.parent, "dataset": stats.as_dict(),
               "anchored_states": round(anchored_share(train), 4), **result.figures,
               "seconds": result.seconds}
    name = register_trained(
        ctx.db, ctx.store, name=p.name, job_id=job.id,
        save=lambda path: save_rl_checkpoint(path, result.pn, result.an, result.critic,
                                             blob["config"], cfg, options),
        config={**config, "rl": cfg.as_dict(), "policy": options}, summary=summary,
        curves=result.curves)
    phase_file.unlink(missing_ok=True)
    return {"policy": name, **summary}
