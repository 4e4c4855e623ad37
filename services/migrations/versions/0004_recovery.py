"""recovery: the last dispatch and heartbeat of every unit of work, stall tracking

The table ``tasks`` records, for each unit of work (a shard's sampling or summary, a job's or
a study's reduction), the id of the message last sent for it and the heartbeat of the process
running it, so that the recovery sweep can tell lost work from queued or running work. The
shards' ``task_id`` column moves there. Units of unfinished jobs have no row after the upgrade:
the first sweep finds them absent from the broker and dispatches them again (idempotently).

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15 08:00:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "tasks",
        sa.Column("key", sa.String(length=96), primary_key=True),
        sa.Column(
            "job_id",
            sa.String(length=32),
            sa.ForeignKey("jobs.id", ondelete="CASCADE"),
            nullable=True,
        ),
        sa.Column(
            "study_id",
            sa.String(length=32),
            sa.ForeignKey("studies.id", ondelete="CASCADE"),
            nullable=True,
        ),
        sa.Column("task_id", sa.String(length=64), nullable=False),
        sa.Column("dispatched_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("heartbeat_at", sa.DateTime(timezone=True), nullable=True),
    )
    op.create_index("ix_tasks_job_id", "tasks", ["job_id"])
    op.create_index("ix_tasks_study_id", "tasks", ["study_id"])
    for table in ("jobs", "studies"):
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.add_column(
                sa.Column("stalled_since", sa.DateTime(timezone=True), nullable=True)
            )
            batch_op.add_column(
                sa.Column("recoveries", sa.Integer(), nullable=False, server_default="0")
            )
    with op.batch_alter_table("shards", schema=None) as batch_op:
        batch_op.drop_column("task_id")


def downgrade() -> None:
    with op.batch_alter_table("shards", schema=None) as batch_op:
        batch_op.add_column(sa.Column("task_id", sa.String(length=64), nullable=True))
    for table in ("studies", "jobs"):
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.drop_column("recoveries")
            batch_op.drop_column("stalled_since")
    op.drop_index("ix_tasks_study_id", table_name="tasks")
    op.drop_index("ix_tasks_job_id", table_name="tasks")
    op.drop_table("tasks")
