"""`flatcell bench robustness`: what a changed picture costs each policy (docs/perception.md).

`evaluate` jobs, run in this process on the stored Table 2 seeds (Type I, buckles, at most 10
operations), for each appearance set: clean, then each held-out set with the new perception
(``auto``: the cell's background model) and, for the policies that predate it, with the old
one (``white-on-black``). Rows: final and one-operation success, mean operations, and how many
trials the confidence check refused. Needs a bootstrapped data directory (`flatcell bootstrap`:
the seed list and the shipped policies).

Settings by environment, for runs split over processes: FLATCELL_BENCH_POLICIES (comma-
separated; default the shipped learned policies), FLATCELL_BENCH_SETS (default clean and the
held-out sets), FLATCELL_BENCH_OLD (policies also run with the old pipeline; default il@1 and
rl@2), FLATCELL_BENCH_SEEDS (default 50).
"""

from __future__ import annotations

import os
import time
from typing import Any

from sqlalchemy import func, or_, select

from flatcell.appearances import CLEAN, HELD_OUT


def _env_list(name: str, default: list[str]) -> list[str]:
    raw = os.environ.get(name, "")
    return [p.strip() for p in raw.split(",") if p.strip()] or default


def _refused(job_id: int) -> dict[str, int]:
    from cli.common import session
    from flatcell.db.models import Job, Trial

    with session() as s:
        shards = select(Job.id).where(or_(Job.id == job_id, Job.parent_id == job_id))
        rows = s.execute(select(Trial.policy, func.count(Trial.id))
                         .where(Trial.job_id.in_(shards), Trial.status == "refused")
                         .group_by(Trial.policy)).all()
    return {policy: int(n) for policy, n in rows}


def run(*, quick: bool = False) -> dict[str, Any]:
    from cli.run_here import run_job_here

    policies = _env_list("FLATCELL_BENCH_POLICIES",
                         ["learned/il@1", "learned/rl@2", "learned/rl@3",
                          "learned/rl@5", "learned/rl@7"])
    sets = _env_list("FLATCELL_BENCH_SETS", [CLEAN, *HELD_OUT])
    old = set(_env_list("FLATCELL_BENCH_OLD", ["learned/il@1", "learned/rl@2"]))
    seeds = 1 if quick else int(os.environ.get("FLATCELL_BENCH_SEEDS", "50"))
    if quick:
        policies, sets = policies[:1], sets[:2]
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    for appearance in sets:
        runs = [("auto", policies)]
        if appearance != CLEAN and [p for p in policies if p in old]:
            runs.append(("white-on-black", [p for p in policies if p in old]))
        for perception, names in runs:
            started = time.perf_counter()
            ran = run_job_here("evaluate", {"policies": names, "seed_list": "table2",
                                            "seeds": seeds, "appearance": appearance,
                                            "perception": perception}, follow=False)
            refused = _refused(ran.job_id)
            for r in (ran.result or {}).get("rows", []):
                rows.append({"appearance": appearance, "perception": perception,
                             "policy": r["policy"], "trials": r["trials"],
                             "final_success_rate": r["final_success_rate"],
                             "one_op_success_rate": r["one_op_success_rate"],
                             "mean_operations": r["mean_operations"],
                             "refused": refused.get(r["policy"], 0), "job_id": ran.job_id,
                             "seconds": round(time.perf_counter() - started, 1)})
    return {"seeds": seeds, "rows": rows, "seconds": round(time.perf_counter() - t0, 1)}
