"""Fleets through the service (issue 29): a long CSV or JSON, embedded (SQLite and
PostgreSQL) and on Celery workers with a worker killed mid-fleet, equal to the library's
document and the command line's CSV; bad input is a 4xx naming the field; paging."""

from __future__ import annotations

import io
import time
from typing import Any

import pytest
from fastapi.testclient import TestClient

from pidpole.api.main import create_app
from pidpole.services.db import session_scope
from pidpole.services.models import Run
from pidpole.services.settings import Settings
from pidpole_core.fleet import fleet, read_long
from pidpole_core.fleet.synthetic import synthetic_fleet, write_long
from pidpole_core.fleet.tune import write_csv
from pidpole_core.serialize import jsonable

from .helpers import Worker, service_env, wait_finished

FAST: dict[str, Any] = dict(sweep_interval=0.5, heartbeat_interval=0.5, heartbeat_timeout=4.0)
OPTIONS = {"samples": 2000}


def without_timing(doc):
    return {k: v for k, v in doc.items() if k != "timing"}


@pytest.fixture(scope="module")
def fleet_csv(tmp_path_factory):
    loops = [d for d, _ in synthetic_fleet(12, seed=8)]
    return write_long(tmp_path_factory.mktemp("fleet") / "fleet.csv", loops, interleave=True)


@pytest.fixture(scope="module")
def library(fleet_csv):
    """The reference: the same loops through the library, in-process."""
    return jsonable(fleet(read_long(fleet_csv, loop="loop"), OPTIONS))


def embedded(url, **overrides):
    return TestClient(create_app(Settings(database_url=url, broker_url="", **FAST | overrides),
                                 migrate=True))  # fmt: skip


def submit_csv(c, path, headers=None, **query):
    params = {"loop": "loop", "samples": 2000, **query}
    r = c.post("/v1/fleets", params=params, content=path.read_bytes(),
               headers={"content-type": "text/csv", **(headers or {})})  # fmt: skip
    assert r.status_code == 202, r.text
    assert r.headers["location"] == f"/v1/fleets/{r.json()['id']}"
    return r.json()["id"]


def finished(c, fid, headers=None, timeout=240):
    done = wait_finished(c, f"/v1/fleets/{fid}", headers=headers, timeout=timeout, interval=0.3)
    assert done["status"] == "succeeded", done
    assert done["progress"] == {"done": 12, "total": 12}
    return c.get(f"/v1/fleets/{fid}/result", headers=headers).json()


def test_embedded_fleet_equals_the_library_for_any_batch_size(database_url, fleet_csv, library):
    with embedded(database_url) as c:
        fid = submit_csv(c, fleet_csv, batch=5)
        doc = finished(c, fid)
        page = c.get(f"/v1/fleets/{fid}/loops", params={"offset": 10, "limit": 5}).json()
        csv_text = c.get(f"/v1/fleets/{fid}/result.csv")
        one = finished(c, submit_csv(c, fleet_csv, batch=1))
    assert without_timing(doc) == without_timing(library)
    assert without_timing(one) == without_timing(library)
    assert page["total"] == 12 and [d["loop"] for d in page["items"]] == ["L00011", "L00012"]
    expected = io.StringIO()
    write_csv(library, expected)
    assert csv_text.headers["content-type"].startswith("text/csv")
    assert csv_text.text == expected.getvalue()


def test_a_json_fleet_is_the_csv_fleet(tmp_path, fleet_csv):
    loops = list(read_long(fleet_csv, loop="loop"))[:4]
    body = {"loops": [{"loop": d.loop, "t": d.t.tolist(), "u": d.u.tolist(), "y": d.y.tolist()}
                      for d in loops], **OPTIONS}  # fmt: skip
    lib = jsonable(fleet(loops, OPTIONS))
    with embedded(f"sqlite:///{tmp_path / 'j.db'}") as c:
        r = c.post("/v1/fleets", json=body)
        assert r.status_code == 202, r.text
        done = wait_finished(c, f"/v1/fleets/{r.json()['id']}", timeout=120, interval=0.3)
        doc = c.get(f"/v1/fleets/{r.json()['id']}/result").json()
    assert done["status"] == "succeeded" and done["progress"]["total"] == 4
    assert without_timing(doc) == without_timing(lib)


@pytest.mark.parametrize(
    ("params", "body", "headers", "code", "loc"),
    [
        ({}, b"loop,t,u,y\nA,0,0,0\n", {"content-type": "text/csv"}, 422, ["query", "loop"]),
        ({"loop": "tag"}, b"loop,t,u,y\nA,0,0,0\n", {"content-type": "text/csv"}, 422,
         ["query", "loop"]),
        ({"loop": "loop", "samples": 0}, b"loop,t\n", {"content-type": "text/csv"}, 422,
         ["query", "samples"]),
        ({"loop": "loop", "preset": "x"}, b"loop,t\n", {"content-type": "text/csv"}, 422,
         ["query", "preset"]),
        ({"loop": "loop"}, b"loop,t,u,y\n,0,0,0\n", {"content-type": "text/csv"}, 422,
         ["body"]),  # a row without a loop id: the body's fault
        ({}, b'{"loops": []}', {"content-type": "application/json"}, 422, ["body", "loops"]),
        ({}, b'{"loops": [{"loop": "A", "t": [0], "u": [0], "y": [0]}], "current": {"A": [1]}}',
         {"content-type": "application/json"}, 422, ["body", "current"]),
        ({}, b'{"loops": [{"loop": "A", "t": [0], "u": [0], "y": [0]},'
             b' {"loop": "A", "t": [0], "u": [0], "y": [0]}]}',
         {"content-type": "application/json"}, 422, ["body", "loop"]),
        ({"loop": "loop"}, b"loop,t,u,y\n", {"content-type": "text/plain"}, 415, None),
        ({"loop": "loop"}, b"loop,t,u,y\n" + b"A,0,0,0\n" * 30, {"content-type": "text/csv"},
         413, None),
    ],
)  # fmt: skip
def test_bad_fleet_input_is_a_4xx_naming_the_field(tmp_path, params, body, headers, code, loc):
    with embedded(f"sqlite:///{tmp_path / 'bad.db'}", max_fleet_rows=20) as c:
        r = c.post("/v1/fleets", params=params, content=body, headers=headers)
        assert r.status_code == code, r.text
        if loc is not None:
            locs = [d["loc"][: len(loc)] for d in r.json()["detail"]]
            assert loc in locs, r.json()
        assert c.get("/v1/fleets").json()["total"] == 0  # nothing stored


def test_cancel_and_isolation_by_key(tmp_path, fleet_csv):
    alice, bob = {"Authorization": "Bearer alice"}, {"Authorization": "Bearer bob"}
    with embedded(f"sqlite:///{tmp_path / 'k.db'}", api_keys="alice,bob") as c:
        fid = submit_csv(c, fleet_csv, headers=alice, samples=200_000)
        assert c.get(f"/v1/fleets/{fid}", headers=bob).status_code == 404
        assert c.get(f"/v1/fleets/{fid}/loops", headers=bob).status_code == 404
        assert c.delete(f"/v1/fleets/{fid}", headers=alice).json()["status"] == "cancelled"
        r = c.get(f"/v1/fleets/{fid}/result.csv", headers=alice)
        assert r.status_code == 409 and "cancelled" in r.json()["detail"]


@pytest.fixture
def celery_fleet_service(database_url, redis_server, queue_prefix):
    settings = dict(database_url=database_url, broker_url=redis_server,
                    queue_prefix=queue_prefix, **FAST)  # fmt: skip
    with TestClient(create_app(Settings(**settings), migrate=True)) as client:
        yield client, settings


def test_celery_fleet_survives_a_killed_worker_and_equals_the_library(
    celery_fleet_service, fleet_csv, library
):
    c, settings = celery_fleet_service
    worker = Worker(service_env(**settings)).start()
    try:
        fid = submit_csv(c, fleet_csv, batch=3)
        deadline = time.time() + 120
        while c.get(f"/v1/fleets/{fid}").json()["progress"]["done"] < 3:
            assert time.time() < deadline
            time.sleep(0.05)
        worker.kill()  # mid-fleet: pieces delivered to it are lost with it
        worker = Worker(worker.env).start()
        doc = finished(c, fid, timeout=300)
    finally:
        worker.stop()
    assert without_timing(doc) == without_timing(library)  # no loop lost, none twice
    with session_scope(settings["database_url"]) as s:
        run = s.get(Run, fid)
        assert run is not None and run.recoveries >= 1 and run.units_done == 12


def test_a_fleet_survives_redis_restarted_empty_mid_fleet(database_url, queue_prefix, fleet_csv,
                                                          library):  # fmt: skip
    from .helpers import private_redis

    redis_proc = private_redis()
    settings = dict(database_url=database_url, broker_url=redis_proc.url,
                    queue_prefix=queue_prefix, **FAST)  # fmt: skip
    worker = Worker(service_env(**settings))
    try:
        with TestClient(create_app(Settings(**settings), migrate=True)) as c:
            worker.start()
            fid = submit_csv(c, fleet_csv, batch=2)
            deadline = time.time() + 120
            while c.get(f"/v1/fleets/{fid}").json()["progress"]["done"] < 2:
                assert time.time() < deadline
                time.sleep(0.05)
            redis_proc.kill()  # every queued and delivered piece is gone
            time.sleep(1)
            redis_proc.start()  # back, empty
            doc = finished(c, fid, timeout=300)
    finally:
        worker.stop()
        redis_proc.kill()
    assert without_timing(doc) == without_timing(library)
    with session_scope(database_url) as s:
        run = s.get(Run, fid)
        assert run is not None and run.recoveries >= 1


def test_a_fleet_survives_postgresql_refusing_connections_mid_fleet(pg_database, redis_server,
                                                                    queue_prefix, fleet_csv,
                                                                    library):  # fmt: skip
    # the database's fault for fleets, as jobs and certifications have it: every process
    # reaches PostgreSQL through a proxy that is cut for longer than the retries last
    from .helpers import proxied_database

    proxy, through = proxied_database(pg_database)
    settings = dict(database_url=through, broker_url=redis_server, queue_prefix=queue_prefix,
                    outage_tolerance=2.0, retry_backoff_max=1.0, **FAST)  # fmt: skip
    with TestClient(create_app(Settings(**settings), migrate=True)) as c:
        worker = Worker(service_env(**settings)).start()
        try:
            fid = submit_csv(c, fleet_csv, batch=2)
            deadline = time.time() + 120
            while c.get(f"/v1/fleets/{fid}").json()["progress"]["done"] < 2:
                assert time.time() < deadline
                time.sleep(0.05)
            proxy.cut()
            assert c.get(f"/v1/fleets/{fid}").status_code == 503
            time.sleep(8)  # the in-flight pieces give up
            proxy.restore()
            doc = finished(c, fid, timeout=300)
        finally:
            worker.stop()
            proxy.cut()
    assert without_timing(doc) == without_timing(library)  # no loop lost, none twice


def test_limits_hold_before_the_work_is_done(tmp_path, fleet_csv):
    # review: the loops were all parsed before their number was checked; JSON skipped the
    # row limit; a column the query names wrongly was a fleet of unreadable loops
    url = f"sqlite:///{tmp_path / 'lim.db'}"
    with embedded(url, max_fleet_loops=5, max_fleet_rows=1000) as c:
        r = c.post("/v1/fleets", params={"loop": "loop"}, content=fleet_csv.read_bytes()[:20000],
                   headers={"content-type": "text/csv"})  # fmt: skip
        assert r.status_code in (413, 422), r.text
        many = "loop,t,u,y\n" + "".join(f"L{k},0,0,0\n" for k in range(50))
        r = c.post("/v1/fleets", params={"loop": "loop"}, content=many,
                   headers={"content-type": "text/csv"})  # fmt: skip
        assert r.status_code == 422 and "at most 5" in r.text, r.text
        zeros = [0.0] * 600
        body = {"loops": [{"loop": n, "t": zeros, "u": zeros, "y": zeros} for n in "AB"]}
        assert c.post("/v1/fleets", json=body).status_code == 413
        for query, loc in (({"time": "when"}, ["query", "time"]),
                           ({"time_unit": "fortnight"}, ["query", "time_unit"]),
                           ({"decimal": ";"}, ["query", "decimal"])):  # fmt: skip
            three = "".join(many.splitlines(keepends=True)[:4])
            r = c.post("/v1/fleets", params={"loop": "loop", **query}, content=three,
                       headers={"content-type": "text/csv"})  # fmt: skip
            assert r.status_code == 422, r.text
            assert loc in [d["loc"] for d in r.json()["detail"]], r.json()
        assert c.get("/v1/fleets").json()["total"] == 0


def test_a_fleet_body_that_is_not_what_its_mark_says_is_a_422_and_a_lost_file_a_503(tmp_path):
    from fastapi import HTTPException

    from pidpole.api.routes.fleets import _read_csv

    columns = {"loop": "loop", "time": "t", "input": "u", "output": "y", "delimiter": None,
               "decimal": None, "time_unit": "s"}  # fmt: skip
    broken = tmp_path / "broken.csv"
    broken.write_bytes("loop,t,u,y\nA,0,0,0\n".encode("utf-16") + b"\x00")  # odd length
    for source in (str(broken), broken.read_bytes()):  # the spooled file, the bytes: alike
        with pytest.raises(HTTPException) as err:
            _read_csv(source, columns, 10)
        assert err.value.status_code == 422 and err.value.detail[0]["loc"] == ["body"]
    with pytest.raises(HTTPException) as err:
        _read_csv(str(tmp_path / "gone.csv"), columns, 10)
    assert err.value.status_code == 503
