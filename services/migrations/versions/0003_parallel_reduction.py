"""parallel reduction: per-shard statistics and summaries, the job's reduction plan

Shards stored before this revision hold their masks in the old format (zlib-compressed npz,
no per-block gain sums). Finished jobs keep them (they are read back as they are). The shards
of unfinished jobs are reset so that they are computed again in the new format when the job
resumes: their result would need the sums the old format lacks. A downgrade resets them the
same way; the masks of jobs finished under this revision stay in the new format, which the
older code cannot read.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-13 12:00:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None

_UNFINISHED = "SELECT id FROM jobs WHERE status IN ('queued', 'running', 'reducing')"


def upgrade() -> None:
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.add_column(sa.Column("plan", sa.JSON(none_as_null=True), nullable=True))
        batch_op.add_column(sa.Column("reduce_stage", sa.String(length=16), nullable=True))
    with op.batch_alter_table("shards", schema=None) as batch_op:
        batch_op.add_column(sa.Column("stats", sa.LargeBinary(), nullable=True))
        batch_op.add_column(sa.Column("summary", sa.LargeBinary(), nullable=True))
    op.execute(f"UPDATE shards SET status = 'queued', blob = NULL WHERE job_id IN ({_UNFINISHED})")
    op.execute("UPDATE jobs SET status = 'running', shards_done = 0 WHERE status = 'reducing'")
    op.execute("UPDATE jobs SET shards_done = 0 WHERE status IN ('queued', 'running')")


def downgrade() -> None:
    # the new-format shards of unfinished jobs cannot be read by the old code: recompute them
    op.execute(f"UPDATE shards SET status = 'queued', blob = NULL WHERE job_id IN ({_UNFINISHED})")
    op.execute("UPDATE jobs SET status = 'running', shards_done = 0 WHERE status = 'reducing'")
    op.execute("UPDATE jobs SET shards_done = 0 WHERE status IN ('queued', 'running')")
    with op.batch_alter_table("shards", schema=None) as batch_op:
        batch_op.drop_column("summary")
        batch_op.drop_column("stats")
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.drop_column("reduce_stage")
        batch_op.drop_column("plan")
