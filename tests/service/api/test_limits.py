"""Bounded requests, bounded work, limits that hold under concurrency, and clean errors
(issue 13): each finding of the probe as a test."""

from __future__ import annotations

import json
import math
import subprocess
import threading
import time

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pidpole.api.main import create_app
from pidpole.services.settings import Settings
from pidpole_core import design, test_bench

from ..helpers import PIDPOLE, BlackHole, serve_live, service_env, wait_finished

SMALL = {"plant": {"name": "G5"}, "samples": 200_000, "seed": 7, "preset": "published"}


def client_for(url, **overrides):
    base = dict(database_url=url, broker_url="", shard_samples=65536)
    return TestClient(create_app(Settings(**base | overrides), migrate=True))


# --- bounded requests --------------------------------------------------------------------


def test_a_large_body_is_413_before_it_is_read(sqlite_url):
    big = json.dumps({**SMALL, "kp_from": ["s1"] * 400_000}).encode()  # ~2.4 MB
    assert len(big) > 2_000_000
    with client_for(sqlite_url) as c:
        t0 = time.perf_counter()
        r = c.post("/v1/jobs", content=big, headers={"content-type": "application/json"})
        assert r.status_code == 413 and "larger than" in r.json()["detail"]
        assert time.perf_counter() - t0 < 5

        def chunks():  # no Content-Length: streamed, counted as it comes
            for i in range(0, len(big), 65536):
                yield big[i : i + 65536]

        r = c.post("/v1/jobs", content=chunks(), headers={"content-type": "application/json"})
        assert r.status_code == 413
        # step-test data has a limit of its own (many rows are its nature)
        rows = (f"{i * 0.1},{int(i >= 10)},{1 - math.exp(-max(i - 20, 0) / 50)}\n"
                for i in range(60_000))  # fmt: skip
        csv = "t,u,y\n" + "".join(rows)
        assert 1_000_000 < len(csv) < 16_000_000
        r = c.post("/v1/identify", content=csv, headers={"content-type": "text/csv"})
        assert r.status_code == 200, r.text
        assert len(r.text) < 20_000


def test_with_keys_a_body_without_a_key_is_401_unread(sqlite_url):
    big = b"{" + b" " * 5_000_000 + b"}"
    with client_for(sqlite_url, api_keys="k1") as c:
        r = c.post("/v1/jobs", content=big, headers={"content-type": "application/json"})
        assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
        r = c.post("/v1/jobs", json=SMALL, headers={"Authorization": "Bearer wrong"})
        assert r.status_code == 401
        r = c.post("/v1/jobs", json=SMALL, headers={"Authorization": "Bearer k1"})
        assert r.status_code == 202


@pytest.mark.parametrize(
    "field, value, loc, words",
    [
        ("pole_types", ["real"] * 5000, ["body", "pole_types"], "at most 3"),
        ("kp_from", ["s1"] * 15, ["body", "kp_from"], "at most 14"),
        ("pole_types", ["real", "real"], ["body", "pole_types"], "listed twice"),
        ("kp_from", ["s1", "s2", "s1"], ["body", "kp_from"], "listed twice"),
        ("kp_from", ["bogus"] * 10, ["body", "kp_from", 0], "10 items"),
    ],
)
def test_lists_are_capped_and_one_error_names_the_field(sqlite_url, field, value, loc, words):
    with client_for(sqlite_url) as c:
        r = c.post("/v1/jobs", json={**SMALL, field: value})
    assert r.status_code == 422
    detail = r.json()["detail"]
    assert len(detail) == 1, detail  # one error per field, not one per item
    assert detail[0]["loc"] == loc and words in detail[0]["msg"], detail
    assert len(r.content) < 2000


def test_messages_quote_a_short_prefix_of_the_input(sqlite_url):
    with client_for(sqlite_url) as c:
        r = c.post("/v1/jobs", json={**SMALL, "plant": {"name": "G" + "x" * 60}})
        assert r.status_code == 422 and len(r.content) < 1000
        r = c.post("/v1/jobs", json={**SMALL, "plant": {"name": "Gx" * 20}})
        assert r.status_code == 422 and "unknown plant 'GxGxGx" in r.text and "..." in r.text
        csv = "t,u," + "y" * 100_000 + "\n0,0,0\n"
        r = c.post("/v1/identify", content=csv, headers={"content-type": "text/csv"})
        assert r.status_code == 422 and len(r.content) < 1000


@pytest.mark.parametrize(
    "raw, words",
    [
        (b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
        (b'{"samples": ' + b"1" * 5001 + b"}", "too many digits"),
    ],
)
def test_unparsable_bodies_say_why(sqlite_url, raw, words):
    with client_for(sqlite_url) as c:
        r = c.post("/v1/jobs", content=raw, headers={"content-type": "application/json"})
    assert r.status_code == 422 and words in r.json()["detail"][0]["msg"], r.text


# --- bounded work ------------------------------------------------------------------------


ONES = {"Kp": 1, "Ki": 1, "Kd": 1}


@pytest.mark.parametrize(
    "plant, gains, loc",
    [
        ({"name": "G5"}, {"Kp": 1e300, "Ki": 1e300, "Kd": 1e300}, ["body", "gains", "Kp"]),
        ({"K": 1, "L": 1, "T": 1e-78, "zeta": 1}, ONES, ["body", "plant", "T"]),
        ({"K": 1, "L": 1e308, "T": 1, "zeta": 1}, ONES, ["body", "plant", "L"]),
        ({"K": 1e-300, "L": 1e-300, "T": 1e300, "zeta": 1e300}, ONES, ["body", "plant", "L"]),
    ],
)
def test_the_probes_extreme_evaluates_are_422_naming_the_field(sqlite_url, plant, gains, loc):
    with client_for(sqlite_url) as c:
        r = c.post("/v1/evaluate", json={"plant": plant, "gains": gains})
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == loc, r.text


_APP = None


def _evaluate_app():
    global _APP
    if _APP is None:
        import tempfile

        db = tempfile.mkdtemp(prefix="pidpole-extreme-") + "/x.db"
        _APP = TestClient(create_app(Settings(database_url=f"sqlite:///{db}"), migrate=True))
        _APP.__enter__()
    return _APP


# the accepted box's edges, values just outside it, and what floats can be
extreme = st.sampled_from([0.0, -0.0, 5e-324, 1e-300, 1e-12, 1e-9, 1e-6, 1e-3, 0.5, 1.0, 2.0,
                           1e3, 1e6, 1e9, 1e12, 1e15, 1e300, 1.7976931348623157e308])  # fmt: skip
signed = st.tuples(extreme, st.booleans()).map(lambda p: -p[0] if p[1] else p[0])


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(K=signed, L=extreme, T=extreme, zeta=extreme, Kp=signed, Ki=signed, Kd=signed)
def test_evaluate_and_convert_answer_any_extreme_numbers_with_200_or_422(K, L, T, zeta, Kp, Ki, Kd):
    c = _evaluate_app()
    gains = {"Kp": Kp, "Ki": Ki, "Kd": Kd}
    plant = {"K": K, "L": L, "T": T, "zeta": zeta}
    r = c.post("/v1/evaluate", json={"plant": plant, "gains": gains})
    assert r.status_code in (200, 422), r.text
    r = c.post("/v1/convert", json={"gains": gains, "filter_n": 10, "ts": 0.1})
    assert r.status_code in (200, 422), r.text


def test_a_busy_service_answers_503_with_retry_after_and_stays_healthy(sqlite_url):
    with client_for(sqlite_url, compute_slots=1, compute_wait=0.0) as c:
        slots = c.app.state.compute_slots
        assert c.portal.call(slots.acquire, 1.0)  # another computation holds the only slot
        try:
            body = {"plant": {"name": "G5"}, "gains": {"Kp": 1, "Ki": 0.5, "Kd": 0.2}}
            r = c.post("/v1/evaluate", json=body)
            assert r.status_code == 503 and r.headers["retry-after"] == "1"
            assert c.get("/healthz").status_code == 200
        finally:
            c.portal.call(slots.release)
        assert c.post("/v1/evaluate", json=body).status_code == 200


# --- limits under concurrency ------------------------------------------------------------


def test_thirty_concurrent_submissions_with_limit_8_admit_exactly_8(database_url):
    app = create_app(
        Settings(
            database_url=database_url,
            broker_url="",
            shard_samples=65536,
            max_active_jobs_per_key=8,
            embedded_workers=1,
        ),
        migrate=True,
    )
    server, thread, base = serve_live(app)
    try:
        barrier, codes = threading.Barrier(30), []
        body = {**SMALL, "samples": 2_000_000}

        def submit():
            with httpx.Client(base_url=base, timeout=60) as h:
                barrier.wait()
                codes.append(h.post("/v1/jobs", json=body).status_code)

        threads = [threading.Thread(target=submit) for _ in range(30)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(90)
        assert sorted(codes) == [202] * 8 + [429] * 22, sorted(codes)
        with httpx.Client(base_url=base) as h:
            for job in h.get("/v1/jobs", params={"limit": 50}).json()["items"]:
                h.delete(f"/v1/jobs/{job['id']}")
    finally:
        server.should_exit = True
        thread.join(20)


def test_studies_and_their_samples_count_against_the_key(sqlite_url):
    with client_for(sqlite_url, max_samples=100_000_000, max_active_samples_per_key=5_000_000,
                    max_study_plants=50) as c:  # fmt: skip
        plants = [{"K": 1, "L": 1 + i / 100, "T": 1, "zeta": 1} for i in range(50)]
        huge = {"plants": plants, "samples": 100_000_000}
        r = c.post("/v1/studies", json=huge)  # 5e9 samples: can never fit
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "samples"]
        first = c.post("/v1/jobs", json={**SMALL, "samples": 4_000_000})
        assert first.status_code == 202
        r = c.post("/v1/studies", json={"plants": [{"name": "G2"}, {"name": "G5"}],
                                        "samples": 1_000_000})  # fmt: skip
        assert (
            r.status_code == 429 and "budget" in r.json()["detail"] and "retry-after" in r.headers
        )
        c.delete(f"/v1/jobs/{first.json()['id']}")
        r = c.post("/v1/studies", json={"plants": [{"name": "G2"}, {"name": "G5"}],
                                        "samples": 2000, "robustness_plants": 10, "cost": False,
                                        "report": False})  # fmt: skip
        assert r.status_code == 202
        study = wait_finished(c, f"/v1/studies/{r.json()['id']}")
        # the study's design jobs are listed with the study they belong to, and can be left out
        jobs = c.get("/v1/jobs").json()["items"]
        assert {j["study_id"] for j in jobs} == {None, study["id"]}
        alone = c.get("/v1/jobs", params={"standalone": True}).json()
        assert alone["total"] == 1 and alone["items"][0]["study_id"] is None
        assert c.get("/v1/jobs", params={"standalone": False}).json()["total"] == 2


# --- clean errors ------------------------------------------------------------------------

ID_ROUTES = ["/v1/jobs/{}", "/v1/jobs/{}/result", "/v1/jobs/{}/points", "/v1/studies/{}",
             "/v1/studies/{}/result", "/v1/studies/{}/report"]  # fmt: skip


def test_ids_that_cannot_exist_are_404_and_offsets_are_bounded(database_url):
    with client_for(database_url) as c:
        for bad in ("abc%00def", "x" * 32, "0" * 33, "%C3%A9"):
            for route in ID_ROUTES:
                r = c.get(route.format(bad))
                assert r.status_code == 404, (route, bad, r.text)
            assert c.delete(f"/v1/jobs/{bad}").status_code == 404
            assert c.delete(f"/v1/studies/{bad}").status_code == 404
        for listing in ("/v1/jobs", "/v1/studies"):
            r = c.get(listing, params={"offset": 9223372036854775808})
            assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "offset"]


def test_a_database_nobody_migrated_is_503_naming_pidpole_migrate(database_url, redis_server):
    settings = Settings(database_url=database_url, broker_url=redis_server, queue_prefix="nomig-")
    with TestClient(create_app(settings)) as c:  # Celery mode: the API does not migrate
        for method, path in [("GET", "/v1/jobs"), ("POST", "/v1/jobs"), ("GET", "/v1/studies"),
                             ("GET", "/v1/jobs/" + "0" * 32)]:  # fmt: skip
            r = c.request(method, path, json=SMALL if method == "POST" else None)
            assert r.status_code == 503, (path, r.text)
            assert "pidpole migrate" in r.json()["detail"] and "retry-after" in r.headers
        ready = c.get("/readyz")
        assert ready.status_code == 503
        assert "pidpole migrate" in ready.json()["checks"]["database"]


def test_an_unreachable_database_is_503_without_internals(tmp_path):
    settings = Settings(database_url="postgresql://nobody@127.0.0.1:1/none", broker_url="")
    with TestClient(create_app(settings, migrate=False)) as c:
        r = c.get("/v1/jobs")
        assert r.status_code == 503 and r.json() == {
            "detail": "the database is unavailable; try again shortly"
        }
        ready = c.get("/readyz").json()
        assert ready["checks"]["database"] == "unreachable"


def test_migrate_failures_are_one_line_naming_the_database(pg_url):
    from sqlalchemy.engine import make_url

    missing = make_url(pg_url).set(database="pidpole_does_not_exist", password="s3cret")
    url = missing.render_as_string(hide_password=False)
    out = subprocess.run([*PIDPOLE, "migrate"], env=service_env(url), capture_output=True,
                         text=True, timeout=60)  # fmt: skip
    assert out.returncode == 1
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert "pidpole_does_not_exist" in lines[0] and "does not exist" in lines[0]
    assert "s3cret" not in lines[0]


# --- points, HTTP details ----------------------------------------------------------------


def test_a_page_of_points_regenerates_only_its_blocks(sqlite_url, monkeypatch):
    import pidpole_core.tuning.pipeline.points as points

    samples = 6 * 65536 + 11
    lib = design(test_bench()["G5"], samples, 7, preset="published")
    kf = lib.selected["real"]
    every = lib.stable_points("real", kf)  # the library's own regeneration of all points
    with client_for(sqlite_url) as c:
        jid = c.post("/v1/jobs", json={**SMALL, "samples": samples}).json()["id"]
        assert wait_finished(c, f"/v1/jobs/{jid}")["status"] == "succeeded"
        drawn: list[int] = []
        real = points.block_samples  # type: ignore[attr-defined]

        def counted(*a):
            drawn.append(a[2])  # the block drawn (space, seed, block, samples)
            return real(*a)

        monkeypatch.setattr(points, "block_samples", counted)
        for offset, limit in [(0, 5), (len(every) // 2, 1000), (len(every) - 3, 10)]:
            drawn.clear()
            page = c.get(f"/v1/jobs/{jid}/points",
                         params={"offset": offset, "limit": limit}).json()  # fmt: skip
            assert page["total"] == len(every)
            assert np.array_equal(np.array(page["items"]), every[offset : offset + limit])
            # the blocks the page covers, one after the other, not all seven
            assert drawn == list(range(drawn[0], drawn[0] + len(drawn))), drawn
            assert len(drawn) <= (2 if limit <= 10 else 4), drawn
        past = c.get(f"/v1/jobs/{jid}/points", params={"offset": len(every)}).json()
        assert past["items"] == [] and past["total"] == len(every)


def test_allow_head_security_headers_and_offline_docs(sqlite_url):
    with client_for(sqlite_url) as c:
        r = c.put("/v1/jobs")
        assert r.status_code == 405 and r.headers["allow"] == "GET, HEAD, POST"
        r = c.patch("/v1/jobs/" + "0" * 32)
        assert r.status_code == 405 and r.headers["allow"] == "DELETE, GET, HEAD"
        head = c.head("/v1/plants")
        get = c.get("/v1/plants")
        assert head.status_code == 200 and head.content == b""
        assert head.headers["content-length"] == get.headers["content-length"]
        assert c.head("/healthz").status_code == 200
        for path in ("/docs", "/redoc"):
            page = c.get(path)
            assert page.status_code == 200
            assert "content-security-policy" in page.headers
            assert page.headers["x-content-type-options"] == "nosniff"
            assert page.headers["x-frame-options"] == "DENY"
            assert "cdn." not in page.text and "https://" not in page.text.split("<body")[0]
            for ref in ("swagger-ui-bundle.js", "redoc.standalone.js"):
                if ref in page.text:
                    assert c.get(f"/static-offline-docs/{ref}").status_code == 200
        assert c.get("/v1/plants").headers["x-content-type-options"] == "nosniff"


def test_a_frozen_broker_or_database_is_503_within_seconds(sqlite_url):
    hole = BlackHole()
    try:
        frozen = Settings(database_url=sqlite_url, broker_url=f"redis://127.0.0.1:{hole.port}/0")
        with TestClient(create_app(frozen, migrate=True)) as c:
            t0 = time.perf_counter()
            r = c.post("/v1/jobs", json=SMALL)
            assert r.status_code == 503 and "not queued" in r.json()["detail"]
            assert time.perf_counter() - t0 < 30
            t0 = time.perf_counter()
            ready = c.get("/readyz")
            assert ready.status_code == 503 and ready.json()["checks"]["broker"] == "unreachable"
            assert time.perf_counter() - t0 < 15
            t0 = time.perf_counter()
            assert c.delete(f"/v1/jobs/{r.json()['job_id']}").status_code == 200
            assert time.perf_counter() - t0 < 30
        db = Settings(database_url=f"postgresql://nobody@127.0.0.1:{hole.port}/x", broker_url="")
        with TestClient(create_app(db, migrate=False)) as c:
            t0 = time.perf_counter()
            r = c.get("/v1/jobs")
            assert r.status_code == 503 and "unavailable" in r.json()["detail"]
            assert time.perf_counter() - t0 < 15
    finally:
        hole.close()


def test_bench_names_are_case_insensitive_over_http_too(sqlite_url):
    with client_for(sqlite_url) as c:
        r = c.post("/v1/evaluate", json={"plant": {"name": "g5"}, "gains": ONES})
        assert r.status_code == 200
        job = c.post("/v1/jobs", json={**SMALL, "plant": {"name": "g5"}})
        assert job.status_code == 202 and job.json()["request"]["plant"]["name"] == "G5"


def _spooled_files(folder) -> list[str]:
    return sorted(p.name for p in folder.glob("pidpole-body-*"))


def test_csv_bodies_are_written_to_a_file_the_parse_reads_and_removed_after(
    sqlite_url, tmp_path, monkeypatch
):
    # a log and a fleet's long log arrive in a temporary file (not in the API's memory); the
    # process that parses them gets its path; it is gone once answered, a 422 or 413 too
    import tempfile

    from pidpole.api import offload

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    seen: list[tuple[str, bool]] = []
    run = offload.Offload.run

    async def spy(self, fn, *args):
        if isinstance(args[0], str):
            seen.append((args[0], (tmp_path / args[0]).exists()))
        return await run(self, fn, *args)

    monkeypatch.setattr(offload.Offload, "run", spy)
    log = "t,u,y\n" + "".join(f"{0.1 * i},{int(i >= 10)},{1 - math.exp(-max(i - 20, 0) / 9)}\n"
                              for i in range(300))  # fmt: skip
    fleet = "loop,t,u,y\n" + "".join(f"L{k},{line}" for k in (1, 2) for line in
                                     log.splitlines(keepends=True)[1:])  # fmt: skip
    with client_for(sqlite_url, fit_processes=0, max_identify_rows=1000) as c:
        r = c.post("/v1/identify", content=log, headers={"content-type": "text/csv"})
        assert r.status_code == 200, r.text
        r = c.post("/v1/fleets", params={"loop": "loop", "samples": 2000}, content=fleet,
                   headers={"content-type": "text/csv"})  # fmt: skip
        assert r.status_code == 202, r.text
        r = c.post("/v1/identify", content="t,u,y\n1,2\n", headers={"content-type": "text/csv"})
        assert r.status_code == 422
        r = c.post("/v1/identify", content="t,u,y\n" + "1,0,0\n" * 1200,
                   headers={"content-type": "text/csv"})  # fmt: skip
        assert r.status_code == 413
        # JSON stays a body in memory (it is parsed whole)
        r = c.post("/v1/identify", json={"t": [0, 1, 2], "u": [0, 1, 1], "y": [0, 0, 1]})
        assert r.status_code in (200, 422)
    assert len(seen) == 3 and all(exists for _, exists in seen)  # the 413 never reached a route
    assert all(str(tmp_path) in path for path, _ in seen)
    assert _spooled_files(tmp_path) == []


def test_no_room_for_a_csv_body_is_503_with_retry_after(sqlite_url, monkeypatch):
    import errno
    import tempfile

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    with client_for(sqlite_url, fit_processes=0) as c:
        monkeypatch.setattr(tempfile, "NamedTemporaryFile", full)
        r = c.post("/v1/identify", content="t,u,y\n0,0,0\n", headers={"content-type": "text/csv"})
    assert r.status_code == 503 and r.headers["retry-after"] == "30"
    assert "no room" in r.json()["detail"]


def test_a_disk_that_fills_while_a_csv_body_is_written_leaves_no_file(
    sqlite_url, tmp_path, monkeypatch
):
    # the writes are buffered: the flush fails, then the close flushes and fails again; the
    # answer is the 503 and the partial file is removed all the same
    import errno
    import tempfile

    real = tempfile.NamedTemporaryFile

    class Full:
        def __init__(self, *args, **kwargs):
            self._file = real(*args, **kwargs)
            self.name = self._file.name

        def write(self, chunk):
            return len(chunk)

        def flush(self):
            raise OSError(errno.ENOSPC, "No space left on device")

        def close(self):
            self._file.close()
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    with client_for(sqlite_url, fit_processes=0) as c:
        monkeypatch.setattr(tempfile, "NamedTemporaryFile", Full)
        r = c.post("/v1/identify", content="t,u,y\n0,0,0\n", headers={"content-type": "text/csv"})
        assert r.status_code == 503 and "no room" in r.json()["detail"]
        assert c.get("/healthz").status_code == 200
    assert _spooled_files(tmp_path) == []
