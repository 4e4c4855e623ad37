"""Certifications through the service (issue 27): embedded (SQLite and PostgreSQL) and on
Celery workers, for any number of ranking pieces, equal to the library's and the command
line's documents; bad input is a 422 naming the field; a failed piece fails the run with the
reason; lost work (a transient fault, a killed worker) is dispatched again and changes
nothing."""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy.exc import OperationalError

from pidpole.api.main import create_app
from pidpole.services.db import session_scope
from pidpole.services.models import Run
from pidpole.services.settings import Settings
from pidpole_core import SOPTD, test_bench
from pidpole_core.certify import Region, certify
from pidpole_core.serialize import jsonable

from ..core.cli._run import run as run_cli
from .helpers import Worker, service_env, wait_finished

G5 = test_bench()["G5"]
BODY = {
    "plant": {"name": "G5"},
    "region": {"K": [0.9, 1.1], "L": [0.8, 1.2], "T": [0.9, 1.1]},
    "samples": 3000,
    "max_ms": 1.9,
}
#: an identified model whose delay's interval is unbounded below
UNBOUNDED_L = {
    "structure": "overdamped",
    "ci95": {"dc_gain": [0.9, 1.1], "L": [None, 1.2], "tau1": [0.9, 1.1], "tau2": [0.9, 1.1]},
}
FAST: dict[str, Any] = dict(sweep_interval=0.5, heartbeat_interval=0.5, heartbeat_timeout=4.0)


def without_timing(doc):
    return {k: v for k, v in doc.items() if k != "timing"}


@pytest.fixture(scope="module")
def library():
    """The reference: the same certification in-process, through the library."""
    region = Region.of(G5, K=(0.9, 1.1), L=(0.8, 1.2), T=(0.9, 1.1))
    return without_timing(jsonable(certify(G5, region, samples=3000, max_ms=1.9).to_dict()))


def embedded(url, **overrides):
    settings = Settings(database_url=url, broker_url="", **FAST | overrides)
    return TestClient(create_app(settings, migrate=True))


def certified(c, body, headers=None):
    r = c.post("/v1/certifications", json=body, headers=headers)
    assert r.status_code == 202, r.text
    cid = r.json()["id"]
    assert r.headers["location"] == f"/v1/certifications/{cid}"
    done = wait_finished(c, f"/v1/certifications/{cid}", headers=headers, timeout=120)
    assert done["status"] == "succeeded", done
    assert done["progress"]["done"] == done["progress"]["total"] > 4
    return cid, c.get(f"/v1/certifications/{cid}/result", headers=headers).json()


def recoveries(url, run_id):
    with session_scope(url) as s:
        run = s.get(Run, run_id)
        assert run is not None
        return run.recoveries


def test_embedded_certification_equals_the_library_for_any_number_of_pieces(database_url, library):
    with embedded(database_url) as c:
        _, one = certified(c, {**BODY, "shards": 1})
        cid, five = certified(c, {**BODY, "shards": 5})
        # the nominal design, 5 ranking pieces, 4 refinements and a proof per attempt, a rule
        # each (no |C S| bound, no shrink: the target is met)
        rules = sum(1 for r in five["classical"].values() if r["gains"] is not None)
        pieces = 1 + 5 + 5 * len(five["method"]["attempts"]) + rules
        assert c.get(f"/v1/certifications/{cid}").json()["progress"]["total"] == pieces
        listed = c.get("/v1/certifications").json()
        # a certification is not a design job, and the jobs' listing does not show it
        assert c.get(f"/v1/jobs/{cid}").status_code == 404
        assert c.get("/v1/jobs").json()["total"] == 0
    assert without_timing(one) == library and without_timing(five) == library
    assert one["certified"] and one["ms_upper_bound"] <= 1.9
    assert listed["total"] == 2 and {i["id"] for i in listed["items"]} >= {cid}


def test_the_identified_models_intervals_certify_as_the_command_line_does(tmp_path):
    from pidpole_core.plants.identification import identify, simulate

    g = SOPTD.from_lags(2.0, 3.0, 1.0, L=0.5)
    t = np.arange(0.0, 60.0, 0.1)
    u = np.where(t >= 5.0, 1.0, 0.0)
    y = simulate(g, t, u) + np.random.default_rng(0).normal(0, 0.01, t.size)
    model = identify(t, u, y, structure="overdamped").to_dict()
    path = tmp_path / "model.json"
    path.write_text(json.dumps(model), encoding="utf-8")
    out = run_cli("certify", "--model", str(path), "--region", "ci95", "--samples", "2000",
                  "--json")  # fmt: skip
    assert out.returncode == 0, out.stderr
    body = {
        "plant": {k: model["plant"][k] for k in ("K", "L", "T", "zeta")},
        "region": "ci95",
        "intervals": {"structure": model["structure"], "ci95": model["ci95"]},
        "samples": 2000,
    }
    with embedded(f"sqlite:///{tmp_path / 'c.db'}") as c:
        _, doc = certified(c, body)
    assert without_timing(doc) == without_timing(json.loads(out.stdout))


@pytest.mark.parametrize(
    ("change", "loc"),
    [
        ({"region": {"L": [2, 3]}}, ["body", "region"]),
        ({"region": {"K": [-1, 1]}}, ["body", "region", "K"]),
        ({"region": {}}, ["body", "region", "ranges"]),
        ({"region": "ci9"}, ["body", "region", "ci95"]),
        ({"region": "ci95"}, ["body"]),
        ({"region": "ci95", "intervals": UNBOUNDED_L}, ["body", "intervals", "ci95", "L"]),
        ({"max_ms": 0.5}, ["body", "max_ms"]),
        ({"max_mks": 5.0}, ["body"]),
        ({"colour": "red"}, ["body", "colour"]),
        ({"samples": 10**9}, ["body", "samples"]),
        ({"plant": {"name": "G99"}}, ["body", "plant", "name"]),
    ],
)
def test_bad_certification_input_is_422_naming_the_field(tmp_path, change, loc):
    with embedded(f"sqlite:///{tmp_path / 'bad.db'}") as c:
        r = c.post("/v1/certifications", json={**BODY, **change})
        assert r.status_code == 422, r.text
        locs = [d["loc"][: len(loc)] for d in r.json()["detail"]]
        assert loc in locs, r.json()
        assert c.get("/v1/certifications").json()["total"] == 0  # nothing stored


def test_cancel_and_isolation_by_key(tmp_path):
    url = f"sqlite:///{tmp_path / 'keys.db'}"
    alice, bob = {"Authorization": "Bearer alice"}, {"Authorization": "Bearer bob"}
    with embedded(url, api_keys="alice,bob") as c:
        cid = c.post("/v1/certifications", json={**BODY, "samples": 50_000}, headers=alice)
        cid = cid.json()["id"]
        assert c.get(f"/v1/certifications/{cid}", headers=bob).status_code == 404
        assert c.get("/v1/certifications", headers=bob).json()["total"] == 0
        gone = c.delete(f"/v1/certifications/{cid}", headers=alice).json()
        assert gone["status"] == "cancelled"
        r = c.get(f"/v1/certifications/{cid}/result", headers=alice)
        assert r.status_code == 409 and "cancelled" in r.json()["detail"]


def test_a_failing_piece_fails_the_certification_with_the_reason(tmp_path, monkeypatch):
    from pidpole.services import runs

    def broken(**_kwargs):
        raise RuntimeError("disk on fire")

    pieces = dict(runs.KINDS["certification"].pieces) | {"refine": broken}
    kind = runs.KINDS["certification"]
    monkeypatch.setitem(runs.KINDS, "certification", type(kind)(kind.model, kind.steps, pieces))
    with embedded(f"sqlite:///{tmp_path / 'f.db'}") as c:
        cid = c.post("/v1/certifications", json=BODY).json()["id"]
        done = wait_finished(c, f"/v1/certifications/{cid}", timeout=60)
    assert done["status"] == "failed"
    assert "piece" in done["error"] and "disk on fire" in done["error"]


def test_a_replay_that_differs_from_the_stored_batches_fails_saying_so(tmp_path, monkeypatch):
    from pidpole.services import runs

    kind = runs.KINDS["certification"]
    calls = []

    def steps(config):  # the first call (the submission) yields the real first batch
        calls.append(1)
        if len(calls) == 1:
            return kind.steps(config)
        return iter([[("rank", {})]])

    monkeypatch.setitem(runs.KINDS, "certification", type(kind)(kind.model, steps, kind.pieces))
    with embedded(f"sqlite:///{tmp_path / 'r.db'}") as c:
        cid = c.post("/v1/certifications", json=BODY).json()["id"]
        done = wait_finished(c, f"/v1/certifications/{cid}", timeout=60)
    assert done["status"] == "failed" and "ReplayMismatch" in done["error"], done


def test_a_transient_fault_of_the_driver_is_recovered_not_fatal(sqlite_url, monkeypatch, library):
    from pidpole.services import runs

    real, faults = runs.advance, list[str]()

    def flaky(url, run_id, dispatcher):
        if not faults:
            faults.append(run_id)
            raise OperationalError("SELECT pieces", {}, ConnectionRefusedError("refused"))
        return real(url, run_id, dispatcher)

    monkeypatch.setattr(runs, "advance", flaky)
    with embedded(sqlite_url) as c:
        cid, doc = certified(c, BODY)
    assert faults == [cid] and without_timing(doc) == library
    assert recoveries(sqlite_url, cid) >= 1  # the sweep dispatched the driver again


@pytest.fixture
def celery_service(database_url, redis_server, queue_prefix):
    settings = dict(database_url=database_url, broker_url=redis_server,
                    queue_prefix=queue_prefix, **FAST)  # fmt: skip
    with TestClient(create_app(Settings(**settings), migrate=True)) as client:
        yield client, settings


def test_celery_certification_equals_the_library_and_survives_a_killed_worker(
    celery_service, library
):
    c, settings = celery_service
    worker = Worker(service_env(**settings)).start()
    try:
        _, doc = certified(c, {**BODY, "shards": 3})
        assert without_timing(doc) == library
        # a worker killed while it holds a piece (the nominal design of many samples)
        r = c.post("/v1/certifications", json={**BODY, "samples": 600_000, "shards": 2})
        cid = r.json()["id"]
        deadline = time.time() + 60
        while c.get(f"/v1/certifications/{cid}").json()["status"] != "running":
            assert time.time() < deadline
            time.sleep(0.02)
        worker.kill()
        worker = Worker(worker.env).start()
        done = wait_finished(c, f"/v1/certifications/{cid}", timeout=180, interval=0.2)
        assert done["status"] == "succeeded", done
    finally:
        worker.stop()
    assert recoveries(settings["database_url"], cid) >= 1
    region = Region.of(G5, K=(0.9, 1.1), L=(0.8, 1.2), T=(0.9, 1.1))
    big = jsonable(certify(G5, region, samples=600_000, max_ms=1.9).to_dict())
    assert without_timing(c.get(f"/v1/certifications/{cid}/result").json()) == without_timing(big)


def test_postgresql_refusing_connections_mid_certification(pg_database, redis_server,
                                                           queue_prefix, library):  # fmt: skip
    from .helpers import proxied_database

    proxy, through = proxied_database(pg_database)
    # every process reaches the database through the proxy; retries give up after 2 s, long
    # before the outage ends
    settings = dict(database_url=through, broker_url=redis_server, queue_prefix=queue_prefix,
                    outage_tolerance=2.0, retry_backoff_max=1.0, **FAST)  # fmt: skip
    with TestClient(create_app(Settings(**settings), migrate=True)) as c:
        worker = Worker(service_env(**settings)).start()
        try:
            cid = c.post("/v1/certifications", json={**BODY, "shards": 3}).json()["id"]
            deadline = time.time() + 60
            while c.get(f"/v1/certifications/{cid}").json()["progress"]["done"] < 1:
                assert time.time() < deadline
                time.sleep(0.02)
            proxy.cut()
            assert c.get(f"/v1/certifications/{cid}").status_code == 503
            time.sleep(8)  # the in-flight steps give up
            proxy.restore()
            done = wait_finished(c, f"/v1/certifications/{cid}", timeout=180, interval=0.2)
        finally:
            worker.stop()
            proxy.cut()
    assert done["status"] == "succeeded", done
    with TestClient(create_app(Settings(**settings | {"database_url": pg_database}))) as c:
        doc = c.get(f"/v1/certifications/{cid}/result").json()
    assert without_timing(doc) == library


def test_a_certification_survives_redis_restarted_empty_mid_run(database_url, queue_prefix,
                                                                 library):  # fmt: skip
    # the broker's fault for certifications, as jobs and fleets have it: every queued and
    # delivered piece gone; the sweep re-dispatches from the database, the document unchanged
    from .helpers import private_redis

    redis_proc = private_redis()
    settings = dict(database_url=database_url, broker_url=redis_proc.url,
                    queue_prefix=queue_prefix, **FAST)  # fmt: skip
    worker = Worker(service_env(**settings))
    try:
        with TestClient(create_app(Settings(**settings), migrate=True)) as c:
            worker.start()
            cid = c.post("/v1/certifications", json={**BODY, "shards": 3}).json()["id"]
            deadline = time.time() + 120
            while c.get(f"/v1/certifications/{cid}").json()["progress"]["done"] < 1:
                assert time.time() < deadline
                time.sleep(0.02)
            redis_proc.kill()
            time.sleep(1)
            redis_proc.start()  # back, empty
            done = wait_finished(c, f"/v1/certifications/{cid}", timeout=180, interval=0.2)
            assert done["status"] == "succeeded", done
            doc = c.get(f"/v1/certifications/{cid}/result").json()
    finally:
        worker.stop()
        redis_proc.kill()
    assert without_timing(doc) == library


def test_extreme_ranges_are_refused_and_runs_count_in_the_sample_budget(tmp_path):
    with embedded(f"sqlite:///{tmp_path / 'b.db'}", max_active_samples_per_key=60_000) as c:
        for region, loc in (({"T": [1e-300, 1e300]}, ["body", "region", "ranges", "T", 0]),
                            ({"L": [0, 1e300]}, ["body", "region", "ranges", "L", 1])):  # fmt: skip
            r = c.post("/v1/certifications", json={**BODY, "region": region})
            assert r.status_code == 422 and loc in [d["loc"] for d in r.json()["detail"]], r.text
        first = c.post("/v1/certifications", json={**BODY, "samples": 50_000})
        assert first.status_code == 202, first.text
        second = c.post("/v1/certifications", json={**BODY, "samples": 20_000})
        assert second.status_code == 429 and "budget" in second.json()["detail"], second.text
        c.delete(f"/v1/certifications/{first.json()['id']}")
