"""Idempotency-Keys scoped per creator: unique (created_by, idempotency_key), not the key alone

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-15
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0007'
down_revision = '0006'
branch_labels = None
depends_on = None

# 0002 left the key's unique constraint unnamed: SQLite reflects it without a name (this
# convention names it for the batch copy), PostgreSQL named it jobs_idempotency_key_key.
NAMING = {"uq": "uq_%(table_name)s_%(column_0_name)s"}
SCOPED = 'uq_jobs_created_by_idempotency_key'


def _key_constraint() -> str:
    for uc in sa.inspect(op.get_bind()).get_unique_constraints('jobs'):
        if uc['column_names'] == ['idempotency_key'] and uc.get('name'):
            return str(uc['name'])
    return 'uq_jobs_idempotency_key'


def upgrade() -> None:
    old = _key_constraint()
    with op.batch_alter_table('jobs', naming_convention=NAMING) as batch:
        batch.drop_constraint(old, type_='unique')
        batch.create_unique_constraint(SCOPED, ['created_by', 'idempotency_key'])


def downgrade() -> None:
    # Keys two creators share cannot stay unique on their own: the later jobs lose theirs.
    op.execute(sa.text(
        "UPDATE jobs SET idempotency_key = NULL WHERE idempotency_key IS NOT NULL AND id NOT IN "
        "(SELECT MIN(id) FROM jobs WHERE idempotency_key IS NOT NULL GROUP BY idempotency_key)"))
    with op.batch_alter_table('jobs') as batch:
        batch.drop_constraint(SCOPED, type_='unique')
        batch.create_unique_constraint('uq_jobs_idempotency_key', ['idempotency_key'])
