"""Cut pieces: each simulated image's, trial's and evaluation row's shape (sim/shapes.py), and
each evaluation row's worst coverage change

Revision ID: 0014
Revises: 0013
Create Date: 2026-12-21
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0014'
down_revision = '0013'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('images') as batch:
        batch.add_column(sa.Column('sim_shape', sa.String(length=16), nullable=True))
    with op.batch_alter_table('trials') as batch:
        batch.add_column(sa.Column('shape', sa.String(length=16), nullable=False,
                                   server_default='square'))
    with op.batch_alter_table('evaluation_rows') as batch:
        batch.add_column(sa.Column('shape', sa.String(length=16), nullable=False,
                                   server_default='square'))
        batch.add_column(sa.Column('worst_coverage_change', sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('evaluation_rows') as batch:
        batch.drop_column('worst_coverage_change')
        batch.drop_column('shape')
    with op.batch_alter_table('trials') as batch:
        batch.drop_column('shape')
    with op.batch_alter_table('images') as batch:
        batch.drop_column('sim_shape')
