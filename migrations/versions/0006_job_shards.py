"""job shards: a trial-running job split into child jobs any worker claims

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-15
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0006'
down_revision = '0005'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('jobs') as batch:
        batch.add_column(sa.Column('parent_id', sa.Integer(), nullable=True))
        batch.add_column(sa.Column('shard_range', sa.JSON(), nullable=True))
        batch.add_column(sa.Column('shards', sa.Integer(), nullable=False, server_default='0'))
        batch.create_foreign_key('fk_jobs_parent_id', 'jobs', ['parent_id'], ['id'],
                                 ondelete='CASCADE')
        batch.create_index('ix_jobs_parent_id', ['parent_id'])


def downgrade() -> None:
    with op.batch_alter_table('jobs') as batch:
        batch.drop_index('ix_jobs_parent_id')
        batch.drop_constraint('fk_jobs_parent_id', type_='foreignkey')
        batch.drop_column('shards')
        batch.drop_column('shard_range')
        batch.drop_column('parent_id')
