"""API keys: `fc_<prefix>_<secret>`, stored as SHA-256 (keys are random, so a slow hash adds
nothing)."""

from __future__ import annotations

import datetime as dt
import hashlib
import hmac
import secrets

from sqlalchemy import select, update
from sqlalchemy.orm import Session, joinedload

from flatcell.db.models import Annotator, ApiKey, Role, utcnow
from flatcell.errors import Conflict, InvalidInput, NotFound


def hash_key(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


def create_key(session: Session, name: str, role: Role | str) -> tuple[Annotator, str]:
    """Create the annotator if new (its role must then match) and a fresh key for it."""
    try:
        role = Role(role)
    except ValueError:
        raise InvalidInput(f"unknown role {role!r}; use one of {[r.value for r in Role]}") from None
    name = name.strip()
    if not name or len(name) > 64:
        raise InvalidInput("a name of 1 to 64 characters is required")
    annotator = session.scalar(select(Annotator).where(Annotator.name == name))
    if annotator is None:
        annotator = Annotator(name=name, role=role)
        session.add(annotator)
    elif annotator.role != role:
        raise Conflict(f"{name!r} already exists with role {annotator.role.value}")
    prefix = secrets.token_hex(4)
    key = f"fc_{prefix}_{secrets.token_urlsafe(24)}"
    session.add(ApiKey(annotator=annotator, prefix=prefix, key_hash=hash_key(key)))
    session.flush()
    return annotator, key


def live_key(session: Session, key: str) -> ApiKey | None:
    """The row of a live key, or None for a malformed, unknown or revoked key."""
    parts = key.split("_", 2)
    if len(parts) != 3 or parts[0] != "fc":
        return None
    # Its annotator in the same statement: the API's key cache refreshes every key this way.
    row = session.scalar(select(ApiKey).options(joinedload(ApiKey.annotator))
                         .where(ApiKey.prefix == parts[1]))
    if row is None or row.revoked_at is not None:
        return None
    if not hmac.compare_digest(row.key_hash, hash_key(key)):
        return None
    return row


def resolve_key(session: Session, key: str) -> Annotator | None:
    """The annotator a live key belongs to, or None for a malformed, unknown or revoked key."""
    row = live_key(session, key)
    return None if row is None else row.annotator


LAST_USED_EVERY_S = 60.0  # a key's last use is written at most this often (one write a minute)


def last_use_stale(row: ApiKey, now: dt.datetime | None = None) -> bool:
    """True when the key's recorded last use is missing or older than LAST_USED_EVERY_S."""
    now = now or utcnow()
    return row.last_used_at is None or \
        (now - row.last_used_at).total_seconds() >= LAST_USED_EVERY_S


def mark_used(session: Session, prefix: str, now: dt.datetime | None = None) -> None:
    """Record that the key was used now."""
    session.execute(update(ApiKey).where(ApiKey.prefix == prefix)
                    .values(last_used_at=now or utcnow()))


def revoke_key(session: Session, prefix: str) -> ApiKey:
    row = session.scalar(select(ApiKey).where(ApiKey.prefix == prefix))
    if row is None:
        raise NotFound(f"no key with prefix {prefix!r}")
    if row.revoked_at is None:
        row.revoked_at = utcnow()
    return row
