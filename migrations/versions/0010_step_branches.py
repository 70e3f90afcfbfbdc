"""Collect jobs can try other pairs from a step's state: step_branches

Revision ID: 0010
Revises: 0009
Create Date: 2026-12-17
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0010'
down_revision = '0009'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        'step_branches',
        sa.Column('id', sa.Integer(), primary_key=True),
        sa.Column('trial_id', sa.Integer(), sa.ForeignKey('trials.id', ondelete='CASCADE'),
                  nullable=False),
        sa.Column('step_index', sa.Integer(), nullable=False),
        sa.Column('branch', sa.Integer(), nullable=False),
        sa.Column('status', sa.String(16), nullable=False),
        sa.Column('action_px', sa.JSON(), nullable=False),
        sa.Column('noise_px', sa.JSON(), nullable=False),
        sa.Column('coverage_after', sa.Float(), nullable=True),
        sa.Column('reward', sa.Float(), nullable=True),
        sa.Column('after_sha', sa.String(64), nullable=True),
        sa.Column('stop_reason', sa.String(16), nullable=True),
        sa.Column('error', sa.Text(), nullable=True),
        sa.Column('created_at', sa.DateTime(), nullable=False),
        sa.UniqueConstraint('trial_id', 'step_index', 'branch'),
    )
    op.create_index('ix_step_branches_trial_id', 'step_branches', ['trial_id'])


def downgrade() -> None:
    op.drop_index('ix_step_branches_trial_id', 'step_branches')
    op.drop_table('step_branches')
