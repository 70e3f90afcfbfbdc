"""The `train` job: labelled images → PN and AN → a checkpoint registered as a policy version."""

from __future__ import annotations

from dataclasses import asdict

from sqlalchemy import update

from flatcell.db.models import AnnotationSource, Job
from flatcell.errors import InvalidInput
from flatcell.export import exportable, samples
from flatcell.jobs.params import TrainParams
from flatcell.jobs.queue import set_progress
from flatcell.learning.data import split, to_arrays
from flatcell.learning.train import TrainConfig, load_checkpoint, save_checkpoint, train_both
from flatcell.policies.registry import checkpoint_file, learned_policy, register_trained
from worker.context import JobContext


def run_train(ctx: JobContext, job: Job, p: TrainParams) -> dict:
    cfg = TrainConfig(**p.shared_with(TrainConfig))  # every field the params have is theirs
    with ctx.db.session() as s:
        anns = exportable(s, sources=tuple(AnnotationSource(x) for x in p.sources),
                          min_human_reward=p.min_human_reward)
        if p.max_samples:
            anns = anns[: p.max_samples]
        if len(anns) < 2:
            raise InvalidInput(f"only {len(anns)} labelled images from {p.sources}; "
                               f"label more (or run a label-oracle job) first")
        data = to_arrays(list(samples(anns, ctx.store, ctx.settings)), cfg.image_size,
                         ctx.settings.grasp_radius_px, cfg.crop_side, cfg.min_grasp_radius)
    train, val = split(data, cfg.val_fraction, cfg.seed)
    pn = None
    if p.pn_from:
        with ctx.db.session() as s:
            row = learned_policy(s, p.pn_from)
        if row is None:
            raise InvalidInput(f"pn_from: no learned policy {p.pn_from!r}")
        pn, _, pn_cfg, _ = load_checkpoint(checkpoint_file(ctx.store, row), name=p.pn_from)
        if (pn_cfg.image_size, pn_cfg.pn_width, pn_cfg.crop_side) != (
                cfg.image_size, cfg.pn_width, cfg.crop_side):
            raise InvalidInput("pn_from: that PN was trained at another image size, width or crop")
        with ctx.db.session(write=True) as s:
            set_progress(s, job.id, 0, cfg.an_epochs)
    done = 0

    def progress(net: str, epoch: int, total: int, metrics: dict[str, float]) -> None:
        nonlocal done
        ctx.between()  # the cell is idle while training: executed labels may run now
        done += 1
        latest = {"network": net, "epoch": epoch, "epochs": total,
                  **{k: round(float(v), 6) for k, v in metrics.items()}}
        with ctx.db.session(write=True) as s:
            set_progress(s, job.id, done)
            # the latest epoch's losses, for the event stream and the CLI (the final result
            # replaces them)
            s.execute(update(Job).where(Job.id == job.id).values(result={"latest": latest}))

    trained = train_both(train, val, cfg, progress, pn=pn)
    an = trained.curves["an"]
    pn_val = trained.curves["pn"]["val_loss"]
    summary = {"samples": trained.samples, "seconds": trained.seconds,
               "val_mse": an["val_mse"][-1], "val_outside": an["val_outside"][-1],
               "pn_val_loss": pn_val[-1] if pn_val else None, "pn_from": p.pn_from}
    name = register_trained(ctx.db, ctx.store, name=p.name, job_id=job.id,
                            save=lambda path: save_checkpoint(path, trained, cfg),
                            config=asdict(cfg), summary=summary, curves=trained.curves)
    return {"policy": name, **summary}
