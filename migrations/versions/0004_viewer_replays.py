"""viewer replays: a 3-D record per step, replay requests per worker

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-13
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0004'
down_revision = '0003'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('steps') as batch:
        batch.add_column(sa.Column('replay_file', sa.String(length=255), nullable=True))
    with op.batch_alter_table('workers') as batch:
        batch.add_column(sa.Column('replay_trial_id', sa.Integer(), nullable=True))
        batch.add_column(sa.Column('replay_step_index', sa.Integer(), nullable=True))
        batch.add_column(sa.Column('replay_seq', sa.Integer(), nullable=False,
                                   server_default='0'))


def downgrade() -> None:
    with op.batch_alter_table('workers') as batch:
        batch.drop_column('replay_seq')
        batch.drop_column('replay_step_index')
        batch.drop_column('replay_trial_id')
    with op.batch_alter_table('steps') as batch:
        batch.drop_column('replay_file')
