"""Perception records: each image's and trial's appearance, the mask outline drawn over the
image, and the confidence check's refusal

Revision ID: 0013
Revises: 0012
Create Date: 2026-12-20
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0013'
down_revision = '0012'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('images') as batch:
        batch.add_column(sa.Column('appearance', sa.JSON(), nullable=True))
        batch.add_column(sa.Column('outline', sa.JSON(), nullable=True))
        batch.add_column(sa.Column('refusal', sa.Text(), nullable=True))
    with op.batch_alter_table('trials') as batch:
        batch.add_column(sa.Column('appearance', sa.JSON(), nullable=True))
        batch.add_column(sa.Column('refusal', sa.Text(), nullable=True))
    with op.batch_alter_table('steps') as batch:
        batch.add_column(sa.Column('outline', sa.JSON(), nullable=True))
        batch.add_column(sa.Column('refusal', sa.Text(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('steps') as batch:
        batch.drop_column('refusal')
        batch.drop_column('outline')
    with op.batch_alter_table('trials') as batch:
        batch.drop_column('refusal')
        batch.drop_column('appearance')
    with op.batch_alter_table('images') as batch:
        batch.drop_column('refusal')
        batch.drop_column('outline')
        batch.drop_column('appearance')
