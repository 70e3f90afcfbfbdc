"""Executed labels and suggestions: sim starts on images, suggestion fields on annotations,
the label_executions table

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-15
"""
from __future__ import annotations

import re

import sqlalchemy as sa
from alembic import op

revision = '0009'
down_revision = '0008'
branch_labels = None
depends_on = None

SIM_NAME = re.compile(r"^sim-(I|II|III|IV)-(buckles|corner)-(\d+)$")


def upgrade() -> None:
    with op.batch_alter_table('images') as batch:
        batch.add_column(sa.Column('sim_seed', sa.Integer(), nullable=True))
        batch.add_column(sa.Column('sim_fabric', sa.String(length=4), nullable=True))
        batch.add_column(sa.Column('sim_tier', sa.String(length=16), nullable=True))
    with op.batch_alter_table('annotations') as batch:
        batch.add_column(sa.Column('suggested_by', sa.String(length=200), nullable=True))
        batch.add_column(sa.Column('suggested_left_id', sa.Integer(), nullable=True))
        batch.add_column(sa.Column('suggested_right_id', sa.Integer(), nullable=True))
        batch.add_column(sa.Column('suggestion_outcome', sa.String(length=16), nullable=True))
        batch.add_column(sa.Column('suggestion_moved_px', sa.Float(), nullable=True))
        batch.create_foreign_key('fk_annotations_suggested_left_id_candidates', 'candidates',
                                 ['suggested_left_id'], ['id'])
        batch.create_foreign_key('fk_annotations_suggested_right_id_candidates', 'candidates',
                                 ['suggested_right_id'], ['id'])
    op.create_table(
        'label_executions',
        sa.Column('id', sa.Integer(), primary_key=True),
        sa.Column('annotation_id', sa.Integer(),
                  sa.ForeignKey('annotations.id', ondelete='CASCADE'), nullable=False,
                  unique=True),
        sa.Column('job_id', sa.Integer(), sa.ForeignKey('jobs.id', ondelete='SET NULL'),
                  nullable=True),
        sa.Column('status', sa.String(length=16), nullable=False),
        sa.Column('action_px', sa.JSON(), nullable=True),
        sa.Column('before_sha', sa.String(length=64), nullable=True),
        sa.Column('after_sha', sa.String(length=64), nullable=True),
        sa.Column('coverage_before', sa.Float(), nullable=True),
        sa.Column('coverage_after', sa.Float(), nullable=True),
        sa.Column('reward', sa.Float(), nullable=True),
        sa.Column('stop_reason', sa.String(length=16), nullable=True),
        sa.Column('error', sa.Text(), nullable=True),
        sa.Column('created_at', sa.DateTime(), nullable=False),
        sa.Column('finished_at', sa.DateTime(), nullable=True),
    )
    # Images rendered by generate jobs before this migration carry their start in their name.
    bind = op.get_bind()
    rows = bind.execute(sa.text(
        "SELECT id, original_name FROM images WHERE source = 'sim'")).all()
    for image_id, name in rows:
        m = SIM_NAME.match(name or "")
        if m:
            bind.execute(sa.text("UPDATE images SET sim_fabric = :f, sim_tier = :t, "
                                 "sim_seed = :s WHERE id = :i"),
                         {"f": m[1], "t": m[2], "s": int(m[3]), "i": image_id})


def downgrade() -> None:
    op.drop_table('label_executions')
    with op.batch_alter_table('annotations') as batch:
        batch.drop_constraint('fk_annotations_suggested_right_id_candidates', type_='foreignkey')
        batch.drop_constraint('fk_annotations_suggested_left_id_candidates', type_='foreignkey')
        for col in ('suggestion_moved_px', 'suggestion_outcome', 'suggested_right_id',
                    'suggested_left_id', 'suggested_by'):
            batch.drop_column(col)
    with op.batch_alter_table('images') as batch:
        for col in ('sim_tier', 'sim_fabric', 'sim_seed'):
            batch.drop_column(col)
