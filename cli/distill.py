"""`flatcell distill`: a shipped policy taught to keep its decisions on varied pictures
(flatcell/learning/distill.py; the data from sim/distill.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import err, fail


def distill(
    teacher: Annotated[Path, typer.Argument(help="the teacher's shipped file (models/rl-2.pt)")],
    out: Annotated[Path, typer.Option(help="where the student's shippable file goes")],
    work: Annotated[Path, typer.Option(help="a folder for the gathered data")] = Path(
        "data/distill"),
    seed_start: Annotated[int, typer.Option(help="the first training seed")] = 300_000,
    count: Annotated[int, typer.Option(help="training seeds (starts)")] = 250,
    pictures: Annotated[int, typer.Option(help="varied pictures per state")] = 4,
    ops: Annotated[int, typer.Option(help="the teacher's operations per start (states after "
                                           "each are taught too)")] = 1,
    epochs: Annotated[int, typer.Option(help="passes over the data")] = 6,
    lr: Annotated[float, typer.Option(help="Adam's learning rate")] = 1e-4,
    print_aug: Annotated[float, typer.Option(help="the share of training rows given a random "
                                                  "printed pattern (0: none)")] = 0.0,
    clean_repeats: Annotated[int, typer.Option(help="times each pass shows a state's clean "
                                                    "picture", min=1)] = 1,
    processes: Annotated[int, typer.Option(help="simulator processes gathering data")] = 2,
    reuse: Annotated[bool, typer.Option(help="train on data already in --work")] = False,
) -> None:
    """Distil a policy onto varied pictures: the teacher sees each simulated state clean, the
    student (the teacher's networks, copied) sees it with the training appearances."""
    import json

    import torch

    from flatcell.config import get_settings
    from flatcell.learning.critic import load_critic
    from flatcell.learning.distill import DistillConfig, distill as run_distill
    from flatcell.learning.train import checkpoint_blob, load_checkpoint
    from flatcell.policies.shipped import SHIPPED, half_precision
    from flatcell.storage import Store
    from sim.distill import gather_parallel, load_parts

    if not teacher.exists():
        fail(f"no teacher file {teacher}")
    work.mkdir(parents=True, exist_ok=True)
    parts = sorted(work.glob("part-*.npz"))
    gathered = {"seed_start": seed_start, "count": count, "pictures": pictures, "ops": ops}
    stats: list[dict] = []
    if not reuse or not parts:
        seeds = list(range(seed_start, seed_start + count))
        library = Store(get_settings().data_dir).sim_library
        parts, stats = gather_parallel(teacher, seeds, pictures=pictures, ops=ops,
                                       out_dir=work, library=library, processes=processes)
        (work / "gather.json").write_text(json.dumps({**gathered, "parts": stats}, indent=1))
        err.print(f"gathered: {stats}")
    else:  # the data's own settings, as its gathering wrote them, not this command's options
        record = json.loads((work / "gather.json").read_text()) \
            if (work / "gather.json").exists() else {}
        if isinstance(record, dict):
            stats = record.pop("parts", [])
            gathered = {k: record[k] for k in gathered if k in record}
        else:  # written before the settings were: the parts' figures only
            stats, gathered = record, {}
    try:
        data = load_parts(parts)
    except ValueError as exc:
        fail(str(exc))
    blob = checkpoint_blob(teacher)
    pn, an, _cfg, options = load_checkpoint(blob)
    critic = load_critic(blob)
    dcfg = DistillConfig(epochs=epochs, lr=lr, print_aug=print_aug,
                         clean_repeats=clean_repeats)
    report = run_distill(pn, an, critic, data, dcfg,
                         progress=lambda e, row: err.print(f"epoch {e + 1}: " + ", ".join(
                             f"{k} {v:.4f}" for k, v in row.items())))
    def half(net: torch.nn.Module) -> dict:
        return half_precision(net.state_dict())

    shipped = {"pn": half(pn), "an": half(an),
               "config": {**blob["config"], "input_norm": "canonical"},
               "policy": options, "curves": {"distill": report["curves"]},
               "summary": {**blob.get("summary", {}), "distilled_from": teacher.name,
                           "distill": {**{k: v for k, v in report.items() if k != "curves"},
                                       "settings": {**gathered, "epochs": epochs, "lr": lr,
                                                    "print_aug": print_aug,
                                                    "clean_repeats": clean_repeats},
                                       "gather": stats}}}
    # The student's parent is its teacher, when the teacher is a shipped policy's file.
    parent = next((item.policy_name for item in SHIPPED
                   if item.path.resolve() == teacher.resolve()), None)
    if parent is not None:
        shipped["summary"]["parent"] = parent
    if critic is not None:
        shipped |= {"critic": half(critic), "critic_config": blob["critic_config"],
                    "rl": blob.get("rl", {})}
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(shipped, out)
    err.print(f"{teacher} → {out} ({out.stat().st_size / 2**20:.1f} MiB); "
              f"{report['states']} states, {report['train_rows']} rows, {report['seconds']} s")
