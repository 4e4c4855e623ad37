"""Alembic migrations on an empty PostgreSQL database and on SQLite."""

import subprocess
import sys
from typing import Any

from sqlalchemy import create_engine, inspect

from pidpole.services.db import normalise_url
from pidpole.services.migrate import alembic_config, upgrade

from .helpers import service_env


def _tables(url):
    engine = create_engine(normalise_url(url))
    try:
        insp = inspect(engine)
        return {t: {c["name"] for c in insp.get_columns(t)} for t in insp.get_table_names()}
    finally:
        engine.dispose()


def _config_as_0002_stored(cfg) -> dict:
    """A design configuration as the service stored it at revision 0002 (the box under
    "space", no stability_pade_order): rows written then must still be read."""
    return {
        "plant": cfg.plant.to_dict() | {"label": cfg.plant.label},
        "samples": cfg.samples,
        "seed": cfg.seed,
        "space": cfg.space.to_dict(),
        "pole_types": list(cfg.pole_types),
        "kp_from": list(cfg.kp_from),
        "formulas": cfg.formulas,
        "pade_order": cfg.pade_order,
        "stability": cfg.stability,
        "random_state": cfg.random_state,
    }


def test_upgrade_an_empty_postgresql_database_and_back(pg_url):
    from alembic import command

    upgrade(pg_url)
    tables = _tables(pg_url)
    assert {"jobs", "shards", "results", "alembic_version"} <= set(tables)
    assert {"id", "status", "config", "n_shards", "shards_done"} <= tables["jobs"]
    assert {"job_id", "index", "blob", "status"} <= tables["shards"]
    assert {"studies", "study_results"} <= set(tables)
    assert {"study_id", "study_plant"} <= tables["jobs"]
    assert {"study_id", "document", "report"} <= tables["study_results"]
    command.downgrade(alembic_config(pg_url), "base")
    assert set(_tables(pg_url)) == {"alembic_version"}
    upgrade(pg_url)  # and forward again
    assert {"jobs", "shards", "results"} <= set(_tables(pg_url))


def test_pidpole_migrate_creates_the_sqlite_schema(tmp_path):
    url = f"sqlite:///{tmp_path / 'fresh.db'}"
    out = subprocess.run(
        [sys.executable, "-m", "pidpole_core.cli", "migrate"],
        env=service_env(url),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert {"jobs", "shards", "results", "studies", "study_results"} <= set(_tables(url))
    # and down to the first revision and up again on SQLite (batch-mode ALTERs)
    from alembic import command

    command.downgrade(alembic_config(url), "0001")
    assert "studies" not in _tables(url) and "study_id" not in _tables(url)["jobs"]
    upgrade(url)
    assert "study_id" in _tables(url)["jobs"]


def test_models_match_the_migrations(tmp_path):
    # autogenerate against the migrated schema finds nothing to add: models and migrations agree
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    from pidpole.services.models import Base

    url = f"sqlite:///{tmp_path / 'm.db'}"
    upgrade(url)
    engine = create_engine(url)
    with engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    engine.dispose()
    assert diff == []


def _old_format_blob(result) -> bytes:
    """A shard blob as revisions 0001-0002 stored it: one zlib-compressed npz holding each
    design's whole packed mask and its total count."""
    import io
    import zlib

    import numpy as np

    arrays: dict[str, Any] = {
        "blocks": np.array([result.first_block, result.last_block]),
        "seconds": np.array([0.5]),
    }
    for (pt, kf), blocks in result.masks.items():
        arrays[f"mask/{pt}/{kf}"] = np.concatenate(blocks)
        arrays[f"count/{pt}/{kf}"] = np.array([result.counts[pt, kf]])
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return zlib.compress(buf.getvalue(), 1)


def test_revision_0003_keeps_finished_jobs_and_recomputes_unfinished_ones(tmp_path):
    """Rows written under revision 0002 (old blob format): a finished job's masks still load
    bit for bit; an unfinished job's shards are reset to be computed again."""
    import json
    import uuid

    import numpy as np
    from sqlalchemy import text

    from pidpole.services.db import session_scope
    from pidpole.services.models import Job, Shard
    from pidpole.services.storage import load_shards
    from pidpole_core import DesignConfig, test_bench
    from pidpole_core.tuning.pipeline import sample_shard
    from pidpole_core.tuning.sampling import BLOCK_SIZE, PRESETS

    url = f"sqlite:///{tmp_path / 'old.db'}"
    upgrade(url, "0002")
    cfg = DesignConfig(test_bench()["G9"], 2 * BLOCK_SIZE + 5, 3, PRESETS["published"])
    shard = sample_shard(cfg, 0, 3)
    engine = create_engine(url)
    ids = {"succeeded": uuid.uuid4().hex, "reducing": uuid.uuid4().hex}
    with engine.begin() as conn:
        for status, jid in ids.items():
            conn.execute(
                text(
                    "INSERT INTO jobs (id, status, request, config, n_shards, shards_done, "
                    "created_at) VALUES (:id, :status, '{}', :config, 1, 1, '2026-12-01')"
                ),
                {"id": jid, "status": status, "config": json.dumps(_config_as_0002_stored(cfg))},
            )
            conn.execute(
                text(
                    'INSERT INTO shards (job_id, "index", first_block, last_block, status, '
                    "attempts, blob) VALUES (:id, 0, 0, 3, 'done', 1, :blob)"
                ),
                {"id": jid, "blob": _old_format_blob(shard)},
            )
    engine.dispose()
    upgrade(url)
    with session_scope(url) as s:
        done = s.get(Job, ids["succeeded"])
        assert done is not None
        _, (back,) = load_shards(s, done)
        for key, blocks in shard.masks.items():
            assert all(np.array_equal(a, b) for a, b in zip(blocks, back.masks[key], strict=True))
            np.testing.assert_array_equal(back.block_counts[key], shard.block_counts[key])
        unfinished = s.get(Job, ids["reducing"])
        assert (unfinished.status, unfinished.shards_done) == ("running", 0)
        (sh,) = s.query(Shard).filter_by(job_id=unfinished.id).all()
        assert sh.status == "queued" and sh.masks is None
        assert done.status == "succeeded" and done.plan is None


def _jobs_at_0006(url: str) -> dict[str, int]:
    """Two jobs stored at revision 0006 (no samples column): their ids and requested samples."""
    import json
    import uuid

    from sqlalchemy import text

    upgrade(url, "0006")
    engine = create_engine(normalise_url(url))
    want = {uuid.uuid4().hex: 200_000, uuid.uuid4().hex: 3 * 10**9}  # above 2**31 too
    with engine.begin() as conn:
        for jid, samples in want.items():
            conn.execute(
                text(
                    "INSERT INTO jobs (id, status, request, config, n_shards, shards_done, "
                    "created_at, recoveries) VALUES (:id, 'queued', :request, '{}', 1, 0, "
                    "'2026-12-01', 0)"
                ),
                {"id": jid, "request": json.dumps({"samples": samples, "seed": 1})},
            )
    engine.dispose()
    return want


def _samples_column(url: str) -> dict[str, int]:
    from sqlalchemy import text

    engine = create_engine(normalise_url(url))
    with engine.connect() as conn:
        rows: dict[str, int] = dict(conn.execute(text("SELECT id, samples FROM jobs")).all())
    engine.dispose()
    return rows


def test_revision_0007_fills_the_samples_of_earlier_jobs_on_sqlite(tmp_path):
    url = f"sqlite:///{tmp_path / 'old.db'}"
    want = _jobs_at_0006(url)
    upgrade(url)
    assert _samples_column(url) == want  # read back from each job's request


def test_revision_0007_fills_the_samples_of_earlier_jobs_on_postgresql(pg_url):
    from alembic import command
    from sqlalchemy import bindparam, text

    command.downgrade(alembic_config(pg_url), "base")  # the session's database, from empty
    want: dict[str, int] = {}
    try:
        want = _jobs_at_0006(pg_url)
        upgrade(pg_url)
        assert _samples_column(pg_url) == want
    finally:  # at the newest revision again, without these rows
        upgrade(pg_url)
        engine = create_engine(normalise_url(pg_url))
        with engine.begin() as conn:
            delete = text("DELETE FROM jobs WHERE id IN :ids")
            conn.execute(delete.bindparams(bindparam("ids", expanding=True)), {"ids": list(want)})
        engine.dispose()
