"""Input types every schema shares (the API's bodies, path and query parameters, the job
params): what the database can hold, so that out-of-range input is refused with a 422 that says
why, and never reaches the driver.

- Integers: SQLite's INTEGER and PostgreSQL's BIGINT are 64-bit; Python's sqlite3 raises
  OverflowError past 2**63 - 1. Ids and offsets are bounded by that, values stored in 32-bit
  columns (seeds, trial and step indices) by 2**31 - 1.
- Text: PostgreSQL refuses NUL (\\x00) in text, in stored values and in query parameters
  alike, so text that is stored or looked up refuses it. (Lone surrogates, which no database
  encodes, are refused by pydantic for every ``str``.)
"""

from __future__ import annotations

from typing import Annotated

from pydantic import AfterValidator, Field

INT64_MAX = 2**63 - 1
INT32_MAX = 2**31 - 1
NO_NUL_PATTERN = r"^[^\x00]*$"


def no_nul(value: str) -> str:
    if "\x00" in value:
        raise ValueError("must not contain NUL characters (\\x00)")
    return value


# `pattern` only documents the rule in the JSON schema; no_nul enforces it with a clear message.
Text = Annotated[str, AfterValidator(no_nul), Field(json_schema_extra={"pattern": NO_NUL_PATTERN})]
Id = Annotated[int, Field(ge=1, le=INT64_MAX)]
Index = Annotated[int, Field(ge=0, le=INT32_MAX)]
