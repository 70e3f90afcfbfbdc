"""step states in the database: any worker of a deployment can take a trial over

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-15
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0005'
down_revision = '0004'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('steps') as batch:
        batch.add_column(sa.Column('state', sa.LargeBinary(), nullable=True))
        batch.drop_column('state_file')


def downgrade() -> None:
    with op.batch_alter_table('steps') as batch:
        batch.add_column(sa.Column('state_file', sa.String(length=255), nullable=True))
        batch.drop_column('state')
