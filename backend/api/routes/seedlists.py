"""Named seed lists: the stored starts an `evaluate` job runs every policy on."""

from __future__ import annotations

from fastapi import APIRouter, Response

from backend.api.deps import DatabaseDep, JobClient, ReadSession, Supervisor
from backend.api.errors import errors
from backend.api.params import NamePath
from backend.api.schemas import ListOf, SeedListCreate, SeedListPublic, SeedListSummary
from flatcell import seedlists
from flatcell.db.models import SeedList

router = APIRouter(prefix="/seed-lists", tags=["seed lists"])


def _public(row: SeedList) -> SeedListPublic:
    return SeedListPublic(name=row.name, seeds=row.seeds, count=len(row.seeds))


@router.post("", status_code=201, response_model=SeedListPublic, responses=errors(409))
def create_seed_list(db: DatabaseDep, _: Supervisor, body: SeedListCreate,
                     response: Response) -> SeedListPublic:
    """Store a new list; 409 if the name is taken, 422 for a bad name or seeds."""
    with db.session(write=True) as s:
        out = _public(seedlists.create_seed_list(s, body.name, body.seeds))
    response.headers["Location"] = f"/api/seed-lists/{out.name}"
    return out


@router.get("", response_model=ListOf[SeedListSummary])
def list_seed_lists(session: ReadSession, _: JobClient) -> object:
    data = [SeedListSummary(name=r.name, count=len(r.seeds))
            for r in seedlists.list_seed_lists(session)]
    return ListOf[SeedListSummary](data=data, count=len(data))


@router.get("/{name}", response_model=SeedListPublic)
def get_seed_list(session: ReadSession, _: JobClient, name: NamePath) -> SeedListPublic:
    return _public(seedlists.get_seed_list(session, name))
