"""server-side admin sessions (logout ends one, log out everywhere all); the folder outside the pairs file's own
that a study's images may resolve into (annotate init --images-root)

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-16
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0003'
down_revision = '0002'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        'admin_sessions',
        sa.Column('id', sa.String(length=32), nullable=False),
        sa.Column('created_at', sa.Float(), nullable=False),
        sa.Column('expires_at', sa.Float(), nullable=False),
        sa.Column('ended_at', sa.Float(), nullable=True),
        sa.PrimaryKeyConstraint('id'),
    )
    with op.batch_alter_table('pairs', schema=None) as batch_op:
        batch_op.add_column(sa.Column('images_root', sa.Text(), nullable=True,
                                      comment='another folder the images may resolve into (annotate init '
                                              '--images-root)'))


def downgrade() -> None:
    with op.batch_alter_table('pairs', schema=None) as batch_op:
        batch_op.drop_column('images_root')
    op.drop_table('admin_sessions')
