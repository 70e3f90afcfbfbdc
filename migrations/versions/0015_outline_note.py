"""Each step's outline note: what a supervisor should know about the outline it was acted on
(a mask completed from the pieces of a print in the table's own colour)

Revision ID: 0015
Revises: 0014
Create Date: 2026-12-24
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0015'
down_revision = '0014'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('steps') as batch:
        batch.add_column(sa.Column('outline_note', sa.Text(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('steps') as batch:
        batch.drop_column('outline_note')
