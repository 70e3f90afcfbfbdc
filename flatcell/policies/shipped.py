"""Policies that ship with the project (models/*.pt with a model card beside each).

`flatcell bootstrap` registers each as `learned/NAME@VERSION` on first run: the checkpoint is
copied into the data directory (so a data directory stays self-contained), and its settings,
figures and training curves, stored in the checkpoint, become the policy version's rows.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from sqlalchemy import select
from sqlalchemy.orm import Session

from flatcell.db.models import PolicyVersion, TrainingMetric
from flatcell.errors import InvalidInput
from flatcell.learning import CHECKPOINT_FORMAT
from flatcell.policies.registry import (
    checkpoint_file,
    file_sha256,
    learned_policy,
    next_version,
    register_policy_version,
)
from flatcell.storage import Store

MODELS = Path(__file__).resolve().parents[2] / "models"


@dataclass(frozen=True)
class Shipped:
    name: str
    version: int
    path: Path

    @property
    def policy_name(self) -> str:
        return f"learned/{self.name}@{self.version}"


SHIPPED = (Shipped("il", 1, MODELS / "il-1.pt"), Shipped("rl", 1, MODELS / "rl-1.pt"),
           Shipped("rl", 2, MODELS / "rl-2.pt"), Shipped("rl", 3, MODELS / "rl-3.pt"),
           Shipped("rl", 4, MODELS / "rl-4.pt"), Shipped("rl", 5, MODELS / "rl-5.pt"),
           Shipped("rl", 6, MODELS / "rl-6.pt"), Shipped("rl", 7, MODELS / "rl-7.pt"))


def register_shipped(session: Session, data_dir: Path, *,
                     say: Callable[[str], None] | None = None) -> list[str]:
    """Register every shipped policy not registered yet; returns the names it added.

    A shipped file is known by its content (SHA-256), not by its name: a file already
    registered under any version is skipped; one whose name and version this data directory
    already holds with other weights (a model replaced in place by a newer release) is never
    registered over them: it becomes the next free version of its name, and ``say`` is told.
    """
    added = []
    for item in SHIPPED:
        if not item.path.exists():
            continue
        sha = file_sha256(item.path)
        if session.scalar(select(PolicyVersion.id).where(PolicyVersion.name == item.name,
                                                         PolicyVersion.sha256 == sha)):
            continue
        version = item.version
        held = learned_policy(session, item.policy_name)
        if held is not None:
            copy = checkpoint_file(Store(data_dir), held)
            if held.sha256 is None and copy.exists() and file_sha256(copy) == sha:
                held.sha256 = sha  # registered before hashes were recorded: the same file
                continue
            version = next_version(session, item.name)
            if say is not None:
                theirs = (held.sha256 or "unrecorded")[:12]
                say(f"models/{item.path.name} is not the {item.policy_name} this data "
                    f"directory registered before (sha256 {sha[:12]}, not {theirs}): it is "
                    f"registered as learned/{item.name}@{version}, and "
                    f"{item.policy_name} keeps its weights")
        blob = torch.load(item.path, map_location="cpu", weights_only=True)
        rel = Store.checkpoint_rel(item.name, version)
        dest = Store(data_dir).path(rel)  # where checkpoint_file finds it
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(item.path, dest)
        rl = {"critic": True, "parent": blob["summary"].get("parent"), "rl": blob["rl"]} \
            if "critic" in blob else {}
        row = register_policy_version(
            session, name=item.name, version=version, checkpoint=rel,
            config={**blob["config"], **rl, "policy": blob.get("policy", {})},
            summary={**blob.get("summary", {}), "shipped": item.path.name},
            curves=blob.get("curves", {}), sha256=sha,
            format_version=int(blob.get("format", CHECKPOINT_FORMAT)))
        added.append(row.policy_name)
    return added


def half_precision(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """A network's weights as they ship: floating tensors in half precision."""
    return {k: v.half() if v.is_floating_point() else v for k, v in state.items()}


def pack(session: Session, data_dir: Path, policy: str, out: Path, *,
         options: dict[str, Any], parent: str | None = None) -> int:
    """Write learned/NAME@V as a shippable file: half-precision weights, its settings, decision
    options, summary and curves in one blob. Returns the file's size in bytes. ``parent``
    names an RL policy's parent as it ships (a round trained from `learned/r1@1` that ships
    as `learned/rl@1`); the summary keeps the name it was trained from."""
    row = learned_policy(session, policy)
    if row is None:
        raise InvalidInput(f"unknown policy {policy!r}")
    blob = torch.load(checkpoint_file(Store(data_dir), row), map_location="cpu",
                      weights_only=True)
    half = {net: half_precision(blob[net]) for net in ("pn", "an", "critic") if net in blob}
    extra = {k: blob[k] for k in ("critic_config", "rl") if k in blob}  # RL policies
    curves: dict[str, dict[str, list[float]]] = {}
    for m in session.scalars(select(TrainingMetric).where(TrainingMetric.policy_id == row.id)
                             .order_by(TrainingMetric.epoch)):
        curves.setdefault(m.network, {}).setdefault(m.name, []).append(m.value)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save({**half, **extra, "config": blob["config"], "policy": options, "curves": curves,
                "summary": {**(row.summary or {}), "trained_as": policy,
                            **({"parent": parent, "trained_parent": (row.summary or {})
                                .get("parent")} if parent else {})}}, out)
    return out.stat().st_size
