"""initial schema

Revision ID: 0001
Revises: 
Create Date: 2026-12-14
"""
from __future__ import annotations

from alembic import op
import sqlalchemy as sa


revision = '0001'
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('site_settings',
    sa.Column('key', sa.String(length=64), nullable=False),
    sa.Column('value', sa.Text(), nullable=False),
    sa.PrimaryKeyConstraint('key')
    )
    op.create_table('studies',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=64), nullable=False),
    sa.Column('per_pair', sa.Integer(), nullable=False),
    sa.Column('config', sa.JSON(), nullable=False),
    sa.Column('created_at', sa.Float(), nullable=False),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('name')
    )
    op.create_table('annotators',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('study_id', sa.Integer(), nullable=False),
    sa.Column('hash', sa.String(length=32), nullable=False, comment='salted hash of platform + platform id; the only id exported'),
    sa.Column('platform', sa.String(length=16), nullable=False),
    sa.Column('platform_id', sa.Text(), nullable=False, comment='raw platform id, for paying/rejecting on the platform; never exported'),
    sa.Column('review', sa.String(length=8), nullable=True, comment='last decision for the annotator as a whole'),
    sa.Column('created_at', sa.Float(), nullable=False),
    sa.ForeignKeyConstraint(['study_id'], ['studies.id'], ),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('study_id', 'hash', name='uq_annotators_study_hash')
    )
    with op.batch_alter_table('annotators', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_annotators_study_id'), ['study_id'], unique=False)

    op.create_table('invites',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('study_id', sa.Integer(), nullable=False),
    sa.Column('token_hash', sa.String(length=64), nullable=False),
    sa.Column('created_at', sa.Float(), nullable=False),
    sa.ForeignKeyConstraint(['study_id'], ['studies.id'], ),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('token_hash')
    )
    with op.batch_alter_table('invites', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_invites_study_id'), ['study_id'], unique=False)

    op.create_table('pairs',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('study_id', sa.Integer(), nullable=False),
    sa.Column('pair_id', sa.String(length=256), nullable=False),
    sa.Column('seq', sa.Integer(), nullable=False, comment='1-based import order in the study (SoSci BXnn maps to seq nn)'),
    sa.Column('pub', sa.String(length=32), nullable=False, comment='random public id used in image URLs'),
    sa.Column('env_id', sa.String(length=256), nullable=False),
    sa.Column('image_root', sa.Text(), nullable=False, comment="folder the record's image paths are relative to"),
    sa.Column('data', sa.JSON(), nullable=False, comment='the ltrrie.core.records.Pair record'),
    sa.Column('is_gold', sa.Boolean(), nullable=False),
    sa.Column('gold', sa.JSON(), nullable=True, comment='what a gold task expects'),
    sa.Column('created_at', sa.Float(), nullable=False),
    sa.ForeignKeyConstraint(['study_id'], ['studies.id'], ),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('pub'),
    sa.UniqueConstraint('study_id', 'pair_id', name='uq_pairs_study_pair')
    )
    with op.batch_alter_table('pairs', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_pairs_study_id'), ['study_id'], unique=False)

    op.create_table('sessions',
    sa.Column('id', sa.String(length=32), nullable=False),
    sa.Column('study_id', sa.Integer(), nullable=False),
    sa.Column('annotator_id', sa.Integer(), nullable=False),
    sa.Column('platform_session', sa.String(length=256), nullable=False),
    sa.Column('params', sa.JSON(), nullable=False, comment='platform URL parameters (completion URL)'),
    sa.Column('created_at', sa.Float(), nullable=False),
    sa.Column('completed_at', sa.Float(), nullable=True),
    sa.ForeignKeyConstraint(['annotator_id'], ['annotators.id'], ),
    sa.ForeignKeyConstraint(['study_id'], ['studies.id'], ),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('annotator_id', 'platform_session', name='uq_sessions_annotator_platform')
    )
    with op.batch_alter_table('sessions', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_sessions_annotator_id'), ['annotator_id'], unique=False)

    op.create_table('tasks',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('study_id', sa.Integer(), nullable=False),
    sa.Column('pair_id', sa.Integer(), nullable=False),
    sa.Column('slot', sa.Integer(), nullable=False),
    sa.Column('order_key', sa.Integer(), nullable=False, comment='random order of hand-out within a slot round'),
    sa.Column('state', sa.String(length=8), nullable=False),
    sa.Column('lease_id', sa.String(length=32), nullable=True, comment='the lease holding the slot (leased) or whose annotation fills it (done)'),
    sa.Column('lease_expires_at', sa.Float(), nullable=True),
    sa.ForeignKeyConstraint(['pair_id'], ['pairs.id'], ),
    sa.ForeignKeyConstraint(['study_id'], ['studies.id'], ),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('pair_id', 'slot', name='uq_tasks_pair_slot')
    )
    with op.batch_alter_table('tasks', schema=None) as batch_op:
        batch_op.create_index('ix_tasks_expiry', ['study_id', 'state', 'lease_expires_at'], unique=False)
        batch_op.create_index('ix_tasks_open', ['study_id', 'state', 'slot', 'order_key'], unique=False)
        batch_op.create_index(batch_op.f('ix_tasks_pair_id'), ['pair_id'], unique=False)

    op.create_table('leases',
    sa.Column('id', sa.String(length=32), nullable=False),
    sa.Column('study_id', sa.Integer(), nullable=False),
    sa.Column('pair_id', sa.Integer(), nullable=False),
    sa.Column('task_id', sa.Integer(), nullable=True, comment='null for gold tasks'),
    sa.Column('annotator_id', sa.Integer(), nullable=False),
    sa.Column('session_id', sa.String(length=32), nullable=False),
    sa.Column('state', sa.String(length=10), nullable=False),
    sa.Column('created_at', sa.Float(), nullable=False),
    sa.Column('expires_at', sa.Float(), nullable=False),
    sa.ForeignKeyConstraint(['annotator_id'], ['annotators.id'], ),
    sa.ForeignKeyConstraint(['pair_id'], ['pairs.id'], ),
    sa.ForeignKeyConstraint(['session_id'], ['sessions.id'], ),
    sa.ForeignKeyConstraint(['study_id'], ['studies.id'], ),
    sa.ForeignKeyConstraint(['task_id'], ['tasks.id'], ),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('pair_id', 'annotator_id', name='uq_leases_pair_annotator')
    )
    with op.batch_alter_table('leases', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_leases_annotator_id'), ['annotator_id'], unique=False)
        batch_op.create_index('ix_leases_session_state', ['session_id', 'state'], unique=False)

    op.create_table('annotations',
    sa.Column('id', sa.String(length=32), nullable=False),
    sa.Column('study_id', sa.Integer(), nullable=False),
    sa.Column('pair_id', sa.Integer(), nullable=False),
    sa.Column('task_id', sa.Integer(), nullable=True),
    sa.Column('lease_id', sa.String(length=32), nullable=True),
    sa.Column('annotator_id', sa.Integer(), nullable=False),
    sa.Column('session_id', sa.String(length=32), nullable=True),
    sa.Column('submission_key', sa.String(length=128), nullable=False),
    sa.Column('instruction', sa.Text(), nullable=False),
    sa.Column('norm_hash', sa.String(length=40), nullable=False, comment='hash of the normalised instruction (exact duplicates)'),
    sa.Column('target_bbox', sa.JSON(), nullable=False),
    sa.Column('receptacle_bbox', sa.JSON(), nullable=False),
    sa.Column('target_instance_id', sa.Integer(), nullable=True),
    sa.Column('receptacle_instance_id', sa.Integer(), nullable=True),
    sa.Column('target_class', sa.String(length=128), nullable=True),
    sa.Column('receptacle_class', sa.String(length=128), nullable=True),
    sa.Column('target_choice', sa.String(length=10), nullable=False, comment='original, candidate or drawn'),
    sa.Column('receptacle_choice', sa.String(length=10), nullable=False),
    sa.Column('seconds', sa.Float(), nullable=True, comment='server-side time on task'),
    sa.Column('client_seconds', sa.Float(), nullable=True),
    sa.Column('status', sa.String(length=8), nullable=False),
    sa.Column('qc_flags', sa.JSON(), nullable=False),
    sa.Column('is_gold', sa.Boolean(), nullable=False),
    sa.Column('origin', sa.String(length=16), nullable=False, comment='site or sosci'),
    sa.Column('created_at', sa.Float(), nullable=False),
    sa.Column('reviewed_at', sa.Float(), nullable=True),
    sa.ForeignKeyConstraint(['annotator_id'], ['annotators.id'], ),
    sa.ForeignKeyConstraint(['lease_id'], ['leases.id'], ),
    sa.ForeignKeyConstraint(['pair_id'], ['pairs.id'], ),
    sa.ForeignKeyConstraint(['session_id'], ['sessions.id'], ),
    sa.ForeignKeyConstraint(['study_id'], ['studies.id'], ),
    sa.ForeignKeyConstraint(['task_id'], ['tasks.id'], ),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('annotator_id', 'submission_key', name='uq_annotations_submission'),
    sa.UniqueConstraint('lease_id'),
    sa.UniqueConstraint('pair_id', 'annotator_id', name='uq_annotations_pair_annotator')
    )
    with op.batch_alter_table('annotations', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_annotations_annotator_id'), ['annotator_id'], unique=False)
        batch_op.create_index(batch_op.f('ix_annotations_pair_id'), ['pair_id'], unique=False)
        batch_op.create_index('ix_annotations_study_created', ['study_id', 'created_at'], unique=False)
        batch_op.create_index('ix_annotations_study_norm', ['study_id', 'norm_hash'], unique=False)
        batch_op.create_index('uq_annotations_live_task', ['task_id'], unique=True, sqlite_where=sa.text("status != 'rejected' AND task_id IS NOT NULL"), postgresql_where=sa.text("status != 'rejected' AND task_id IS NOT NULL"))



def downgrade() -> None:
    with op.batch_alter_table('annotations', schema=None) as batch_op:
        batch_op.drop_index('uq_annotations_live_task', sqlite_where=sa.text("status != 'rejected' AND task_id IS NOT NULL"), postgresql_where=sa.text("status != 'rejected' AND task_id IS NOT NULL"))
        batch_op.drop_index('ix_annotations_study_norm')
        batch_op.drop_index('ix_annotations_study_created')
        batch_op.drop_index(batch_op.f('ix_annotations_pair_id'))
        batch_op.drop_index(batch_op.f('ix_annotations_annotator_id'))

    op.drop_table('annotations')
    with op.batch_alter_table('leases', schema=None) as batch_op:
        batch_op.drop_index('ix_leases_session_state')
        batch_op.drop_index(batch_op.f('ix_leases_annotator_id'))

    op.drop_table('leases')
    with op.batch_alter_table('tasks', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_tasks_pair_id'))
        batch_op.drop_index('ix_tasks_open')
        batch_op.drop_index('ix_tasks_expiry')

    op.drop_table('tasks')
    with op.batch_alter_table('sessions', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_sessions_annotator_id'))

    op.drop_table('sessions')
    with op.batch_alter_table('pairs', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_pairs_study_id'))

    op.drop_table('pairs')
    with op.batch_alter_table('invites', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_invites_study_id'))

    op.drop_table('invites')
    with op.batch_alter_table('annotators', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_annotators_study_id'))

    op.drop_table('annotators')
    op.drop_table('studies')
    op.drop_table('site_settings')
