"""annotation foundation

Revision ID: 0001
Revises:
Create Date: 2026-12-13
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0001'
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('annotators',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=64), nullable=False),
    sa.Column('role', sa.Enum('demonstrator', 'supervisor', 'client', 'admin', name='role', native_enum=False, create_constraint=True, length=16), nullable=False),
    sa.Column('created_at', sa.DateTime(), nullable=False),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('name')
    )
    op.create_table('fabric_types',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('code', sa.String(length=4), nullable=False),
    sa.Column('material', sa.String(length=32), nullable=False),
    sa.Column('area_density_kg_m2', sa.Float(), nullable=False),
    sa.Column('thickness_mm', sa.Float(), nullable=False),
    sa.Column('shear_rigidity_n_mm', sa.Float(), nullable=False),
    sa.Column('young_modulus_mpa', sa.Float(), nullable=False),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('code')
    )
    op.create_table('api_keys',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('annotator_id', sa.Integer(), nullable=False),
    sa.Column('prefix', sa.String(length=16), nullable=False),
    sa.Column('key_hash', sa.String(length=64), nullable=False),
    sa.Column('created_at', sa.DateTime(), nullable=False),
    sa.Column('revoked_at', sa.DateTime(), nullable=True),
    sa.ForeignKeyConstraint(['annotator_id'], ['annotators.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('prefix')
    )
    op.create_table('images',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('sha256', sa.String(length=64), nullable=False),
    sa.Column('source', sa.String(length=16), nullable=False),
    sa.Column('original_name', sa.String(length=255), nullable=True),
    sa.Column('fabric_type_id', sa.Integer(), nullable=True),
    sa.Column('width', sa.Integer(), nullable=False),
    sa.Column('height', sa.Integer(), nullable=False),
    sa.Column('mask_area_px', sa.Integer(), nullable=False),
    sa.Column('full_area_px', sa.Integer(), nullable=False),
    sa.Column('coverage', sa.Float(), nullable=False),
    sa.Column('centroid_x', sa.Float(), nullable=False),
    sa.Column('centroid_y', sa.Float(), nullable=False),
    sa.Column('created_at', sa.DateTime(), nullable=False),
    sa.Column('human_labels', sa.Integer(), server_default='0', nullable=False),
    sa.Column('lease_token', sa.String(length=32), nullable=True),
    sa.Column('leased_by', sa.Integer(), nullable=True),
    sa.Column('lease_started_at', sa.DateTime(), nullable=True),
    sa.Column('lease_expires_at', sa.DateTime(), nullable=True),
    sa.ForeignKeyConstraint(['fabric_type_id'], ['fabric_types.id'], ),
    sa.ForeignKeyConstraint(['leased_by'], ['annotators.id'], ),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('sha256')
    )
    with op.batch_alter_table('images', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_images_lease_token'), ['lease_token'], unique=False)
        batch_op.create_index(batch_op.f('ix_images_human_labels'), ['human_labels'], unique=False)

    op.create_table('candidates',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('image_id', sa.Integer(), nullable=False),
    sa.Column('x', sa.Integer(), nullable=False),
    sa.Column('y', sa.Integer(), nullable=False),
    sa.Column('side', sa.Enum('left', 'right', name='side', native_enum=False, create_constraint=True, length=16), nullable=False),
    sa.ForeignKeyConstraint(['image_id'], ['images.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('image_id', 'x', 'y')
    )
    with op.batch_alter_table('candidates', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_candidates_image_id'), ['image_id'], unique=False)

    op.create_table('annotations',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('image_id', sa.Integer(), nullable=False),
    sa.Column('annotator_id', sa.Integer(), nullable=False),
    sa.Column('kind', sa.Enum('label', 'skip', name='annotation_kind', native_enum=False, create_constraint=True, length=16), nullable=False),
    sa.Column('source', sa.Enum('human', 'oracle', name='annotation_source', native_enum=False, create_constraint=True, length=16), nullable=False),
    sa.Column('left_candidate_id', sa.Integer(), nullable=True),
    sa.Column('right_candidate_id', sa.Integer(), nullable=True),
    sa.Column('skip_reason', sa.Text(), nullable=True),
    sa.Column('lead_time_s', sa.Float(), nullable=True),
    sa.Column('created_at', sa.DateTime(), nullable=False),
    sa.Column('undone_at', sa.DateTime(), nullable=True),
    sa.Column('review', sa.Enum('pending', 'accepted', 'rejected', name='review', native_enum=False, create_constraint=True, length=16), nullable=False),
    sa.Column('review_note', sa.Text(), nullable=True),
    sa.Column('reviewed_by', sa.Integer(), nullable=True),
    sa.CheckConstraint("(kind = 'label' AND left_candidate_id IS NOT NULL AND right_candidate_id IS NOT NULL) OR (kind = 'skip' AND left_candidate_id IS NULL AND right_candidate_id IS NULL)", name='ck_annotation_kind_points'),
    sa.ForeignKeyConstraint(['annotator_id'], ['annotators.id'], ),
    sa.ForeignKeyConstraint(['image_id'], ['images.id'], ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['left_candidate_id'], ['candidates.id'], ),
    sa.ForeignKeyConstraint(['reviewed_by'], ['annotators.id'], ),
    sa.ForeignKeyConstraint(['right_candidate_id'], ['candidates.id'], ),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('annotations', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_annotations_annotator_id'), ['annotator_id'], unique=False)
        batch_op.create_index(batch_op.f('ix_annotations_image_id'), ['image_id'], unique=False)
        batch_op.create_index('uq_annotation_live', ['image_id', 'annotator_id'], unique=True, sqlite_where=sa.text('undone_at IS NULL'), postgresql_where=sa.text('undone_at IS NULL'))

    # The paper's Table 3: rho kg/m^2, T mm, G N/mm, E MPa (frozen here, as migrations are).
    fabric_types = sa.table(
        'fabric_types', sa.column('code', sa.String), sa.column('material', sa.String),
        sa.column('area_density_kg_m2', sa.Float), sa.column('thickness_mm', sa.Float),
        sa.column('shear_rigidity_n_mm', sa.Float), sa.column('young_modulus_mpa', sa.Float),
    )
    rows = [
        ('I', 'cotton', 0.26, 0.28, 0.39, 17.31),
        ('II', 'cotton', 0.24, 0.27, 0.64, 6.60),
        ('III', 'cotton', 0.08, 0.14, 0.47, 22.80),
        ('IV', 'linen', 0.13, 0.18, 0.68, 14.96),
    ]
    keys = ('code', 'material', 'area_density_kg_m2', 'thickness_mm', 'shear_rigidity_n_mm',
            'young_modulus_mpa')
    op.bulk_insert(fabric_types, [dict(zip(keys, row, strict=True)) for row in rows])


def downgrade() -> None:
    with op.batch_alter_table('annotations', schema=None) as batch_op:
        batch_op.drop_index('uq_annotation_live', sqlite_where=sa.text('undone_at IS NULL'), postgresql_where=sa.text('undone_at IS NULL'))
        batch_op.drop_index(batch_op.f('ix_annotations_image_id'))
        batch_op.drop_index(batch_op.f('ix_annotations_annotator_id'))

    op.drop_table('annotations')
    with op.batch_alter_table('candidates', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_candidates_image_id'))

    op.drop_table('candidates')
    with op.batch_alter_table('images', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_images_lease_token'))
        batch_op.drop_index(batch_op.f('ix_images_human_labels'))

    op.drop_table('images')
    op.drop_table('api_keys')
    op.drop_table('fabric_types')
    op.drop_table('annotators')
