"""jobs.samples: a job's sample count as a column, in an index the admission reads alone

A submission's admission sums the samples of the key's active jobs; read from the request's
JSON that meant every active job's row (and on SQLite every page of the write-ahead log they
sit in): 0.3 ms with 20 queued jobs, 1.6 ms with 1000. The column and the covering index
``(owner, status, study_id, samples)`` make it an index search. Rows of earlier revisions are
filled in from their request.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-17 03:20:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.add_column(sa.Column("samples", sa.BigInteger(), nullable=True))
    jobs = sa.table("jobs", sa.column("request", sa.JSON()), sa.column("samples", sa.BigInteger()))
    # as text, then a 64-bit integer (as_integer() casts to a 32-bit INTEGER on PostgreSQL)
    samples = sa.cast(jobs.c.request["samples"].as_string(), sa.BigInteger())
    op.execute(jobs.update().values(samples=samples))
    op.create_index("ix_jobs_admission", "jobs", ["owner", "status", "study_id", "samples"])


def downgrade() -> None:
    op.drop_index("ix_jobs_admission", table_name="jobs")
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("samples")
