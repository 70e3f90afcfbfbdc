"""The `flatcell` command line, assembled from its command groups (one module each). Heavy
modules (the API, the simulator, benchmarks) load only when a command is called."""

from __future__ import annotations

import typer

import sim  # noqa: F401 - MUJOCO_GL's headless default, set before anything imports mujoco
from cli.bench import bench
from cli.bootstrap import bootstrap
from cli.calibrate import calibrate
from cli.cell import cell_app
from cli.db import db_app
from cli.disk import gc
from cli.distill import distill
from cli.evaluate import evaluate
from cli.images import export_dataset, import_images, synth_images
from cli.jobs import jobs_app
from cli.keys import keys_app
from cli.perception import perception_app
from cli.rl import rl_app
from cli.seeds import seeds_app
from cli.ship import ship
from cli.sim import sim_app
from cli.train import train
from cli.workers import serve, up, worker_cmd

app = typer.Typer(help="flatcell: dual-arm fabric flattening.", no_args_is_help=True)

# In this order in `flatcell --help`: the commands, then the groups.
app.command()(serve)
app.command("import-images")(import_images)
app.command("synth-images")(synth_images)
app.command("export-dataset")(export_dataset)
app.command()(bootstrap)
app.command("worker")(worker_cmd)
app.command()(up)
app.command()(train)
app.command()(evaluate)
app.command()(ship)
app.command()(distill)
app.command()(bench)
app.command("calibrate")(calibrate)
app.command("gc")(gc)
app.add_typer(db_app, name="db")
app.add_typer(keys_app, name="keys")
app.add_typer(sim_app, name="sim")
app.add_typer(jobs_app, name="jobs")
app.add_typer(seeds_app, name="seeds")
app.add_typer(rl_app, name="rl")
app.add_typer(cell_app, name="cell")
app.add_typer(perception_app, name="perception")

if __name__ == "__main__":
    app()
