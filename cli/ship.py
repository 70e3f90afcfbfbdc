"""`flatcell ship`: a trained policy packed for the repository (flatcell/policies/shipped.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import err, fail, session
from flatcell.config import get_settings


def ship(
    policy: Annotated[str, typer.Argument(help="the trained learned/NAME@V")],
    out: Annotated[Path, typer.Option(help="where the shippable file goes")],
    decision: Annotated[str, typer.Option(help="an (the paper), pn (the PN map alone) or "
                                          "critic (RL policies: the critic chooses)")] = "an",
    top_k: Annotated[int, typer.Option(help="decision=critic: PN-map pairs the critic scores")]
    = 8,
    avoid_repeats: Annotated[bool,
                             typer.Option(help="never repeat a pull that did nothing")] = True,
    tta: Annotated[bool, typer.Option(help="average over the image's flips")] = False,
    pairs: Annotated[str, typer.Option(help="sides (the paper's left/right split) or any "
                                       "(two points anywhere, arms uncrossed)")] = "sides",
    guard: Annotated[bool, typer.Option(help="RL policies: never execute a pair the critic "
                                        "expects to lose coverage (docs/starts.md)")] = False,
    wrinkle: Annotated[bool, typer.Option(help="decision=critic: the wrinkle baseline's pair is "
                                          "one more the critic scores (docs/starts.md)")]
    = False,
    parent: Annotated[str | None, typer.Option(
        help="RL policies: the parent's shipped name (e.g. learned/rl@1)")] = None,
) -> None:
    """Pack a trained policy for the repository: half-precision weights, settings, curves."""
    from flatcell.jobs.params import decision_fault
    from flatcell.policies.shipped import pack

    if decision not in ("an", "pn", "critic"):
        fail(f"unknown decision {decision!r}; use an, pn or critic")
    if pairs not in ("sides", "any"):
        fail(f"unknown pairs {pairs!r}; use sides or any")
    if fault := decision_fault({"decision": decision, "wrinkle": wrinkle}):
        fail(f"--wrinkle: {fault} (--decision critic)")
    with session() as s:
        size = pack(s, get_settings().data_dir, policy, out,
                    options={"decision": decision, "avoid_repeats": avoid_repeats, "tta": tta,
                             "top_k": top_k, "pairs": pairs, "guard": guard, "wrinkle": wrinkle},
                    parent=parent)
    err.print(f"{policy} → {out} ({size / 2**20:.1f} MiB)")
