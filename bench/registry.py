"""Benchmarks behind `flatcell bench NAME --json`: each returns one dict of figures."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def _annotate(quick: bool) -> dict[str, Any]:
    from bench.annotate import run

    return run(quick=quick)


def _task(quick: bool) -> dict[str, Any]:
    from bench.sim_task import run

    return run(quick=quick)


def _sim(quick: bool) -> dict[str, Any]:
    from bench.sim_speed import run

    return run(quick=quick)


def _queue(quick: bool) -> dict[str, Any]:
    from bench.queue import run

    return run(quick=quick)


def _policy(quick: bool) -> dict[str, Any]:
    from bench.policy import run

    return run(quick=quick)


def _viewer(quick: bool) -> dict[str, Any]:
    from bench.viewer import run

    return run(quick=quick)


def _load(quick: bool) -> dict[str, Any]:
    from bench.load import run

    return run(quick=quick)


def _scale(quick: bool) -> dict[str, Any]:
    from bench.scale import run

    return run(quick=quick)


def _disk(quick: bool) -> dict[str, Any]:
    from bench.disk import run

    return run(quick=quick)


def _imitation(quick: bool) -> dict[str, Any]:
    from bench.imitation import run

    return run(quick=quick)


def _labeller(quick: bool) -> dict[str, Any]:
    from bench.labeller import run

    return run(quick=quick)


def _servo(quick: bool) -> dict[str, Any]:
    from bench.servo import run

    return run(quick=quick)


def _rig(quick: bool) -> dict[str, Any]:
    from bench.rig import run

    return run(quick=quick)


def _soak(quick: bool) -> dict[str, Any]:
    from bench.soak import run

    return run(quick=quick)


def _perception(quick: bool) -> dict[str, Any]:
    from bench.perception import run

    return run(quick=quick)


def _robustness(quick: bool) -> dict[str, Any]:
    from bench.robustness import run

    return run(quick=quick)


BENCHES: dict[str, Callable[[bool], dict[str, Any]]] = {
    "policy": _policy,
    "queue": _queue,
    "annotate": _annotate,
    "task": _task,
    "sim": _sim,
    "viewer": _viewer,
    "imitation": _imitation,
    "load": _load,
    "scale": _scale,
    "disk": _disk,
    "labeller": _labeller,
    "soak": _soak,
    "servo": _servo,
    "rig": _rig,
    "perception": _perception,
    "robustness": _robustness,
}
