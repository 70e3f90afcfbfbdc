"""`flatcell sim demo`: one seeded operation of the simulated cell, drawn."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from cli.common import fail

sim_app = typer.Typer(help="The simulated cell.", no_args_is_help=True)


@sim_app.command("demo")
def sim_demo(
    seed: int = 0,
    fabric: Annotated[str, typer.Option(help="fabric type I–IV")] = "I",
    tier: Annotated[str, typer.Option(help="buckles, corner or crumpled")] = "buckles",
    shape: Annotated[str, typer.Option(
        help="the cut piece: square, rectangle, circle or shirt-front")] = "square",
    policy: Annotated[str, typer.Option(help="oracle or random")] = "oracle",
    out: Annotated[Path, typer.Option(help="where the PNGs go")] = Path("data/demo"),
    overview: Annotated[bool, typer.Option(help="also render the whole cell in 3D")] = False,
) -> None:
    """One seeded operation: before/after PNGs with the points drawn, coverage and reward."""
    import cv2
    import numpy as np

    from flatcell.cell import Action, reward
    from flatcell.perception import perceive
    from sim.cell import SimCell
    from sim.oracle import Oracle

    if policy not in {"oracle", "random"}:
        fail(f"unknown policy {policy!r}; use oracle or random")
    try:
        cell = SimCell(fabric)
        obs = cell.reset(seed, fabric, tier, shape=shape)
    except ValueError as exc:
        fail(str(exc))
    seen = perceive(obs.image, full_area_px=cell.full_area_px)
    if policy == "oracle":
        action = Oracle(cell).choose(obs).action
    else:
        rng = np.random.default_rng(seed)
        c = seen.candidates
        action = Action.from_array(np.concatenate([c.left[rng.integers(len(c.left))],
                                                   c.right[rng.integers(len(c.right))]]))
    out.mkdir(parents=True, exist_ok=True)
    stem = f"seed{seed}-{fabric}-{tier}{'' if shape == 'square' else '-' + shape}-{policy}"
    if overview:  # the whole cell, both pads over their points, before the press
        state = cell.save_state()
        cell.hover(action)
        cv2.imwrite(str(out / f"{stem}-cell.png"),
                    cv2.cvtColor(cell.render("overview", (480, 640)), cv2.COLOR_RGB2BGR))
        cell.restore_state(state)
    outcome = cell.execute(action)
    after = cell.observe()
    cov_after = perceive(after.image, full_area_px=cell.full_area_px).coverage
    from flatcell.vision.maps import draw_points

    for name, img in (("before", obs.image), ("after", after.image)):
        drawn = draw_points(img, [action.left], [action.right], radius_px=4)
        cv2.imwrite(str(out / f"{stem}-{name}.png"), cv2.cvtColor(drawn, cv2.COLOR_RGB2BGR))
    cell.close()
    typer.echo(json.dumps({
        "seed": seed, "fabric": fabric, "tier": tier, "shape": shape, "policy": policy,
        "left_px": action.left, "right_px": action.right, "stop": outcome.stop_reason,
        "travel_m": round(outcome.travel_m, 4), "peak_force_n": round(outcome.peak_force_n, 3),
        "coverage_before": round(seen.coverage, 4), "coverage_after": round(cov_after, 4),
        "reward": round(reward(seen.coverage, cov_after), 4),
        "images": [str(out / f"{stem}-before.png"), str(out / f"{stem}-after.png")],
    }))
