"""Named seed lists: the stored simulated starts an evaluation runs every policy on (paired
comparisons). The migration stores `table2` (seeds 5000–5049); users add their own."""

from __future__ import annotations

import re

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from flatcell.db.models import SeedList
from flatcell.errors import Conflict, InvalidInput, NotFound

SEED_LIMIT = 2**31  # trials store the seed in a 32-bit INTEGER column (PostgreSQL)
MAX_SEEDS = 100_000
_NAME = re.compile(r"[A-Za-z0-9_.-]{1,64}")
_INTEGER = re.compile(r"[+-]?[0-9]+")  # ASCII digits only: int() would also take "1_0" or "٣"


def _out_of_range(seed: int) -> str | None:
    if seed < 0:
        return f"seed {seed} is negative"
    if seed >= SEED_LIMIT:
        return f"seed {seed} is too large (at most {SEED_LIMIT - 1})"
    return None


def parse_seed_file(text: str) -> list[int]:
    """One base-10 integer per line; blank lines are skipped. Refusals name the line."""
    seeds: list[int] = []
    first_line: dict[int, int] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        item = raw.strip()
        if not item:
            continue
        shown = repr(item) if len(item) <= 40 else f"{item[:40]!r}…"
        if not _INTEGER.fullmatch(item):
            raise InvalidInput(f"line {number}: {shown} is not an integer")
        if len(item) > 40:  # int() refuses over 4300 digits; no seed needs more than 10
            raise InvalidInput(f"line {number}: {shown} is too large (at most {SEED_LIMIT - 1})")
        seed = int(item)
        if problem := _out_of_range(seed):
            raise InvalidInput(f"line {number}: {problem}")
        if seed in first_line:
            raise InvalidInput(f"lines {first_line[seed]} and {number}: "
                               f"seed {seed} is listed twice")
        first_line[seed] = number
        seeds.append(seed)
    if not seeds:
        raise InvalidInput("the file holds no seeds")
    return seeds


def validate_name(name: str) -> str:
    # Names are URL path segments (/api/seed-lists/{name}): "." and ".." would not survive.
    if not _NAME.fullmatch(name) or set(name) == {"."}:
        raise InvalidInput(f"seed list name {name!r}: use 1 to 64 letters, digits, '_', '.' "
                           f"or '-' (not only dots)")
    return name


def validate_seeds(seeds: list[int]) -> list[int]:
    """Non-empty, at most MAX_SEEDS, each an int (not a bool) in range, none twice."""
    if not seeds:
        raise InvalidInput("a seed list needs at least one seed")
    if len(seeds) > MAX_SEEDS:
        raise InvalidInput(f"a seed list holds at most {MAX_SEEDS} seeds, not {len(seeds)}")
    seen: set[int] = set()
    for i, seed in enumerate(seeds):
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise InvalidInput(f"seeds[{i}]: {seed!r} is not an integer")
        if problem := _out_of_range(seed):
            raise InvalidInput(f"seeds[{i}]: {problem}")
        if seed in seen:
            raise InvalidInput(f"seeds[{i}]: seed {seed} is listed twice")
        seen.add(seed)
    return list(seeds)


def create_seed_list(session: Session, name: str, seeds: list[int]) -> SeedList:
    """Store a new named list; an existing name is a Conflict. Nothing is written on refusal."""
    validate_name(name)
    clean = validate_seeds(seeds)
    if session.get(SeedList, name) is not None:
        raise Conflict(f"a seed list named {name!r} already exists")
    row = SeedList(name=name, seeds=clean)
    try:
        with session.begin_nested():
            session.add(row)
            session.flush()
    except IntegrityError:  # a concurrent request stored the same name first
        raise Conflict(f"a seed list named {name!r} already exists") from None
    return row


def get_seed_list(session: Session, name: str) -> SeedList:
    row = session.get(SeedList, name)
    if row is None:
        raise NotFound(f"no seed list named {name!r}")
    return row


def list_seed_lists(session: Session) -> list[SeedList]:
    return list(session.scalars(select(SeedList).order_by(SeedList.name)))
