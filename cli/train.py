"""`flatcell train`: imitation learning of PN and AN, a `train` job run in this process."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from cli.common import default
from cli.run_here import run_job_here
from flatcell.jobs.params import TrainParams as P  # every option's default is the job's


def train(
    name: Annotated[str, typer.Option(help="policy name; versions count up")] = default(P, "name"),
    image_size: Annotated[int, typer.Option(help="the networks' input side (paper: 256)")]
    = default(P, "image_size"),
    crop_side: Annotated[int, typer.Option(help="crop at least this many px around the fabric; "
                                           "0: the whole image (paper)")]
    = default(P, "crop_side"),
    pn_epochs: Annotated[int, typer.Option(help="paper: 200")] = default(P, "pn_epochs"),
    an_epochs: Annotated[int, typer.Option(help="paper: 150")] = default(P, "an_epochs"),
    proj_from_epoch: Annotated[int, typer.Option(help="L_proj joins the MSE here")]
    = default(P, "proj_from_epoch"),
    projection: Annotated[bool, typer.Option(help="use the projection loss")]
    = default(P, "use_projection"),
    sources: Annotated[str, typer.Option(help="human, oracle or human,oracle")]
    = default(P, "sources"),
    max_samples: Annotated[int | None, typer.Option()] = default(P, "max_samples"),
    min_human_reward: Annotated[float | None, typer.Option(
        help="leave out human labels whose executed reward is lower")]
    = default(P, "min_human_reward"),
    pn_from: Annotated[str | None, typer.Option(help="reuse learned/NAME@V's PN")]
    = default(P, "pn_from"),
    pn_width: Annotated[int, typer.Option(help="PN base width (authors: 16)")]
    = default(P, "pn_width"),
    pn_batch: int = default(P, "pn_batch"),
    an_batch: int = default(P, "an_batch"),
    pn_lr: Annotated[float, typer.Option(help="paper: 5e-4")] = default(P, "pn_lr"),
    an_lr: Annotated[float, typer.Option(help="paper: 1e-4")] = default(P, "an_lr"),
    min_grasp_radius: Annotated[int, typer.Option(help="PN target disc radius, network px")]
    = default(P, "min_grasp_radius"),
    device: Annotated[str, typer.Option(help="cpu or cuda")] = default(P, "device"),
    seed: int = default(P, "seed"),
) -> None:
    """Imitation learning of PN and AN here and now (a `train` job run in this process)."""
    params = {"name": name, "image_size": image_size, "crop_side": crop_side or None,
              "pn_epochs": pn_epochs,
              "an_epochs": an_epochs, "proj_from_epoch": proj_from_epoch,
              "use_projection": projection, "sources": sources.split(","),
              "max_samples": max_samples, "device": device, "seed": seed,
              "pn_from": pn_from, "pn_width": pn_width, "pn_batch": pn_batch,
              "an_batch": an_batch, "pn_lr": pn_lr, "an_lr": an_lr,
              "min_grasp_radius": min_grasp_radius, "min_human_reward": min_human_reward}
    typer.echo(json.dumps(run_job_here("train", params).result))
