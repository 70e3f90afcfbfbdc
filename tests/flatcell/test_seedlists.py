"""Named seed lists: parsing a user's file and storing a list, on a real database."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from flatcell.db.models import SeedList
from flatcell.db.session import Database
from flatcell.errors import Conflict, InvalidInput
from flatcell.seedlists import create_seed_list, get_seed_list, parse_seed_file


def names(db: Database) -> list[str]:
    with db.session() as s:
        return list(s.scalars(select(SeedList.name).order_by(SeedList.name)))


def test_parse_skips_blank_lines_and_whitespace() -> None:
    assert parse_seed_file("7\n\n  12  \n\t\n0\n2147483647\n") == [7, 12, 0, 2147483647]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("1\n2\nabc\n", "line 3: 'abc' is not an integer"),
        ("1\n2.5\n", "line 2: '2.5' is not an integer"),
        ("1\n\n-4\n", "line 3: seed -4 is negative"),
        ("2147483648\n", "line 1: seed 2147483648 is too large"),
        ("5\n6\n\n5\n", "lines 1 and 4: seed 5 is listed twice"),
        ("", "the file holds no seeds"),
        ("\n   \n\n", "the file holds no seeds"),
    ],
)
def test_parse_refuses_naming_the_line(text: str, message: str) -> None:
    with pytest.raises(InvalidInput) as exc:
        parse_seed_file(text)
    assert message in exc.value.message


def test_create_and_refuse_a_taken_name(db: Database) -> None:
    with db.session(write=True) as s:
        assert create_seed_list(s, "mine-1.v2", [3, 1, 2]).seeds == [3, 1, 2]
    with db.session(write=True) as s:
        with pytest.raises(Conflict, match=r"'mine-1\.v2' already exists"):
            create_seed_list(s, "mine-1.v2", [9])
        with pytest.raises(Conflict, match="'table2' already exists"):
            create_seed_list(s, "table2", [9])
    with db.session() as s:
        assert get_seed_list(s, "mine-1.v2").seeds == [3, 1, 2]
        assert get_seed_list(s, "table2").seeds == list(range(5000, 5050))  # the migration's


@pytest.mark.parametrize(
    ("name", "seeds", "message"),
    [
        ("dup", [1, 2, 1], "seed 1 is listed twice"),
        ("empty", [], "at least one seed"),
        ("neg", [1, -1], "seed -1 is negative"),
        ("big", [2**31], "too large"),
        ("flag", [True], "is not an integer"),
        ("many", list(range(100_001)), "at most 100000 seeds"),
        ("has space", [1], "seed list name 'has space'"),
        ("", [1], "seed list name ''"),
        ("x" * 65, [1], "1 to 64"),
        ("..", [1], "not only dots"),
    ],
)
def test_create_refuses_and_writes_nothing(db: Database, name: str, seeds: list[int],
                                           message: str) -> None:
    # The refusal is caught inside the session, which then commits: nothing may be pending.
    with db.session(write=True) as s, pytest.raises(InvalidInput, match=message):
        create_seed_list(s, name, seeds)
    assert names(db) == ["table2"]
