"""`flatcell evaluate`: the paper's evaluation (Table 2) run in this process."""

from __future__ import annotations

import json
import sys
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape

from cli.common import default, split
from cli.run_here import run_job_here
from flatcell.jobs.params import EvaluateParams as P  # every option's default is the job's


def evaluate(
    policies: Annotated[str, typer.Option(help="comma-separated, e.g. random,wrinkle")],
    seed_list: Annotated[str, typer.Option(help="a stored seed list (`flatcell seeds list`)")],
    fabrics: Annotated[str, typer.Option(help="comma-separated fabric types I–IV")]
    = default(P, "fabrics"),
    tier: Annotated[str, typer.Option(help="buckles, corner or crumpled")] = default(P, "tier"),
    shape: Annotated[str, typer.Option(
        help="the cut piece: square, rectangle, circle or shirt-front")] = default(P, "shape"),
    seeds: Annotated[int | None, typer.Option(help="use only the first N seeds")]
    = default(P, "seeds"),
    max_ops: Annotated[int, typer.Option(help="operations per trial at most")]
    = default(P, "max_ops"),
    appearance: Annotated[str, typer.Option(
        help="the simulated picture: clean, varied or a held-out set (docs/perception.md)")]
    = default(P, "appearance"),
    perception: Annotated[str, typer.Option(
        help="auto (the background model when the cell has one) or white-on-black")]
    = default(P, "perception"),
    do_no_harm: Annotated[bool, typer.Option(
        help="stop a trial that keeps making the cloth worse (off: the paper's protocol)")]
    = default(P, "do_no_harm"),
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
) -> None:
    """The paper's evaluation here and now: an `evaluate` job run in this process (no viewer),
    its Table 2 rows stored as a worker stores them, then printed."""
    params = {"policies": split(policies), "fabrics": split(fabrics), "tier": tier, "shape": shape,
              "seed_list": seed_list, "seeds": seeds, "max_ops": max_ops,
              "appearance": appearance, "perception": perception, "do_no_harm": do_no_harm}
    ran = run_job_here("evaluate", params)
    stored, result = ran.params, ran.result or {}
    out = {"job_id": ran.job_id, "seed_list": stored["seed_list"], "tier": stored["tier"],
           "shape": stored["shape"],
           "max_ops": stored["max_ops"], "appearance": stored["appearance"],
           "perception": stored["perception"], "do_no_harm": stored["do_no_harm"],
           "rows": result.get("rows", [])}
    if as_json:
        sys.stdout.write(json.dumps(out) + "\n")
        return
    from rich.table import Table

    from flatcell.evaluation import TEXT_COLUMNS, Figures

    table = Table(title=f"job {ran.job_id}: seed list {escape(out['seed_list'])}, "
                        f"{out['tier']}, {out['shape']}, at most {out['max_ops']} operations",
                  caption="success rates: final (95% coverage) and after one operation")
    table.add_column("policy", no_wrap=True)
    table.add_column("fabric", no_wrap=True)
    for column in TEXT_COLUMNS:
        table.add_column(column, justify="right", no_wrap=True)
    for r in out["rows"]:
        table.add_row(escape(f"{r['policy']}@{r['policy_version']}"), r["fabric"],
                      *Figures.of(r).cells())
    Console().print(table)
