"""`flatcell rl round`: one round of joint RL in one command.

The round is ordinary jobs, so running workers share it and a rerun of the same command
resumes it (the jobs are found again by their Idempotency-Keys):

1. two `collect` jobs with the parent policy — exploration (σ px of Gaussian noise on each
   coordinate) and exploitation (the policy as is), sharded like API jobs;
2. an `rl` job naming the parent and those collect jobs.

This process works on the round's jobs itself (no viewer) beside any workers that are running.
"""

from __future__ import annotations

import json
import sys
import zlib
from typing import Annotated

import typer

from cli.common import default, err, fail, session
from flatcell.config import get_settings
from flatcell.jobs.params import ROUND1_PRETRAIN_EPOCHS, CollectParams, RLParams

rl_app = typer.Typer(help="Reinforcement learning rounds (paper §3.3).", no_args_is_help=True)


ROUND_MAX_OPS = 5  # a round's collect trials: shorter than a flatten job's (10)


def round_seed_start(parent: str) -> int:
    """A parent's round collects on its own seeds, away from the evaluation seeds (5000s),
    the gap bench's (60000s) and the imitation labels' (100000–200999)."""
    return 1_000_000 + (zlib.crc32(parent.encode()) % 1000) * 100_000


def _run(job_ids: list[int], label: str, here: bool) -> dict[int, dict]:
    """Follow these jobs to their end, working on them here too (``here``); Ctrl-C leaves them
    to their lease, so the same command resumes them. A job that did not succeed exits 1."""
    from cli.progress import follow_all
    from cli.run_here import work_here

    out = work_here(job_ids, lambda: follow_all(job_ids, label), name="rl", here=here,
                    on_interrupt="leave")
    failed = {k: v for k, v in out.items() if v["status"] != "succeeded"}
    if failed:
        for k, v in failed.items():
            err.print(f"job {k} {v['status']}: {v['error'] or ''}")
        raise typer.Exit(1)
    return out


@rl_app.command("round")
def rl_round(
    parent: Annotated[str, typer.Option(help="the learned/NAME@VERSION the round starts from")],
    explore_trials: Annotated[int, typer.Option(help="collect trials with exploration noise")]
    = 500,
    exploit_trials: Annotated[int, typer.Option(help="collect trials of the policy as is")]
    = 500,
    sigma_px: Annotated[float, typer.Option(help="exploration noise per coordinate, px")]
    = default(CollectParams, "sigma_px"),
    branches: Annotated[int, typer.Option(
        help="simulated cell: other candidate pairs tried (and undone) from each collected "
        "state")] = default(CollectParams, "branches"),
    branch_sigma_px: Annotated[float, typer.Option(
        help="how far the branches stray from the policy's pair, px per coordinate")]
    = default(CollectParams, "branch_sigma_px"),
    branch_top: Annotated[int, typer.Option(
        help="of the branches, the policy's next candidate pairs (the rest are noisy)")]
    = default(CollectParams, "branch_top"),
    max_ops: Annotated[int, typer.Option(help="operations per collect trial at most")]
    = ROUND_MAX_OPS,
    seed_start: Annotated[int | None, typer.Option(
        help="the collection's first seed (default: one per parent, see round_seed_start)")]
    = None,
    name: Annotated[str, typer.Option(help="the new policy is learned/NAME@next")]
    = default(RLParams, "name"),
    joint_epochs: Annotated[int, typer.Option(help="joint training passes")]
    = default(RLParams, "joint_epochs"),
    pretrain_epochs: Annotated[int | None, typer.Option(
        help=f"critic pre-training epochs (default: {ROUND1_PRETRAIN_EPOCHS} without a parent "
        "critic, else 0)")] = default(RLParams, "pretrain_epochs"),
    decision: Annotated[str, typer.Option(help="the new policy's default decision: an, pn, "
                                          "critic")] = default(RLParams, "decision"),
    anchor: Annotated[str, typer.Option(help="the actor's imitation target: best (the best "
                                        "pair tried in the state) or parent")]
    = default(RLParams, "anchor"),
    pn_lr: Annotated[float, typer.Option(help="the PN decoder's rate; 0 freezes it")]
    = default(RLParams, "pn_lr"),
    pn_imitation: Annotated[float, typer.Option(
        help="weight of the PN decoder's imitation of the anchor; 0: off")]
    = default(RLParams, "pn_imitation"),
    alpha: Annotated[float, typer.Option(help="TD3+BC's α (the critic's weight)")]
    = default(RLParams, "alpha"),
    with_jobs: Annotated[str, typer.Option(
        help="earlier collect jobs whose tuples join this round's (comma-separated ids)")] = "",
    here: Annotated[bool, typer.Option(help="work on the round in this process too (else "
                                       "only the running workers do)")] = True,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
) -> None:
    """Collect with PARENT, then train a round of joint RL from it: a new policy version."""
    from flatcell.jobs.service import create_job

    try:
        extra = [int(x) for x in with_jobs.split(",") if x.strip()]
    except ValueError:
        fail(f"--with-jobs takes comma-separated job ids, not {with_jobs!r}")
    start = round_seed_start(parent) if seed_start is None else seed_start
    common = {"policy": parent, "max_ops": max_ops, "sigma_px": sigma_px}
    if branches:
        common |= {"branches": branches, "branch_sigma_px": branch_sigma_px,
                   "branch_top": branch_top}
    collect = [("explore", {**common, "trials": explore_trials, "seed_start": start,
                            "explore_fraction": 1.0}),
               ("exploit", {**common, "trials": exploit_trials,
                            "seed_start": start + explore_trials, "explore_fraction": 0.0})]
    collect = [(what, params) for what, params in collect if params["trials"]]
    if not collect:
        fail("nothing to collect: give --explore-trials or --exploit-trials")
    shard = get_settings().shard_trials
    with session(write=True) as s:
        ids = [create_job(s, "collect", params, created_by=None, shard_trials=shard,
                          idempotency_key=f"rl-round {parent} {start} {what}")[0].id
               for what, params in collect]
    named = ", ".join(f"{i} ({what})" for i, (what, _) in zip(ids, collect, strict=True))
    err.print(f"collect jobs {named} with {parent}")
    _run(ids, "collecting", here)
    rl_params = {"parent": parent, "collect_jobs": ids + extra, "name": name,
                 "joint_epochs": joint_epochs, "pretrain_epochs": pretrain_epochs,
                 "decision": decision, "anchor": anchor, "pn_lr": pn_lr,
                 "pn_imitation": pn_imitation, "alpha": alpha}
    with session(write=True) as s:
        rl_id = create_job(s, "rl", rl_params, created_by=None,
                           idempotency_key=f"rl-round {parent} {start} rl")[0].id
    err.print(f"rl job {rl_id}")
    result = _run([rl_id], "training", here)[rl_id]["result"] or {}
    if as_json:
        sys.stdout.write(json.dumps({"collect_jobs": ids, "rl_job": rl_id, **result}) + "\n")
        return
    err.print(f"registered {result.get('policy')}: dataset {result.get('dataset')}, "
              f"held-out rank correlation of Q with R {result.get('val_spearman')}")
