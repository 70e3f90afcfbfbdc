"""Path and query parameter types the routes share, bounded by what the database holds
(flatcell.fields): an id past 2**63 - 1, a negative offset or text with NUL is a 422 that says
so, not a driver error."""

from __future__ import annotations

from typing import Annotated

from fastapi import Path, Query

from flatcell.fields import INT64_MAX, Text

IdPath = Annotated[int, Path(ge=1, le=INT64_MAX, description="a row id")]
IdFilter = Annotated[int | None, Query(ge=1, le=INT64_MAX, description="only this id's")]
Offset = Annotated[int, Query(ge=0, le=INT64_MAX, description="rows to skip")]
NamePath = Annotated[Text, Path(min_length=1, max_length=255)]
TextFilter = Annotated[Text | None, Query(max_length=255)]
