"""The HTTP service with the embedded executor, on SQLite and on PostgreSQL (real databases)."""

import contextlib
import csv
import gc
import io
import json
import os
import subprocess
import sys
import time
import weakref
from dataclasses import replace
from datetime import datetime

import numpy as np
import pytest
from fastapi.testclient import TestClient

from pidpole.api.main import create_app
from pidpole.services.settings import Settings
from pidpole_core import SOPTD, design, test_bench
from pidpole_core.serialize import jsonable

from ..helpers import wait_finished

SMALL = {"plant": {"name": "G5"}, "samples": 200_000, "seed": 7, "preset": "published"}


def client_for(url, **overrides):
    settings = Settings(database_url=url, broker_url="", shard_samples=65536, **overrides)
    return TestClient(create_app(settings, migrate=True))


def wait(client, job_id, headers=None, timeout=180):
    return wait_finished(client, f"/v1/jobs/{job_id}", headers, timeout)


def without_timing(doc):
    return {k: v for k, v in doc.items() if k != "timing"}


def test_job_lifecycle_and_identical_result(database_url):
    with client_for(database_url) as c:
        r = c.post("/v1/jobs", json=SMALL)
        assert r.status_code == 202
        job = r.json()
        assert r.headers["location"] == f"/v1/jobs/{job['id']}"
        assert job["status"] in ("queued", "running") and job["progress"]["total"] == 4
        early = c.get(f"/v1/jobs/{job['id']}/result")
        assert early.status_code in (200, 409)
        done = wait(c, job["id"])
        assert done["status"] == "succeeded" and done["progress"] == {"done": 4, "total": 4}
        assert done["started_at"] and done["finished_at"]
        result = c.get(f"/v1/jobs/{job['id']}/result").json()
    lib = jsonable(design(test_bench()["G5"], 200_000, 7, preset="published").to_dict())
    assert without_timing(result) == without_timing(lib)
    # the job's wall time runs from its first shard's start to its result, which the service
    # records before the job's finish; the CPU-seconds are the steps' own
    t = result["timing"]
    started, finished = (datetime.fromisoformat(done[k]) for k in ("started_at", "finished_at"))
    assert 0 < t["wall_s"] <= (finished - started).total_seconds()
    assert t["sampling_cpu_s"] > 0 and t["reduction_cpu_s"] > 0
    cli = subprocess.run(
        [
            sys.executable,
            "-m",
            "pidpole_core.cli",
            "design",
            "--plant",
            "G5",
            "--samples",
            "200000",
            "--seed",
            "7",
            "--preset",
            "published",
            "--json",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    assert without_timing(json.loads(cli.stdout)) == without_timing(result)


def test_points_json_and_csv_paging(database_url):
    with client_for(database_url) as c:
        jid = c.post("/v1/jobs", json=SMALL).json()["id"]
        wait(c, jid)
        page = c.get(f"/v1/jobs/{jid}/points", params={"pole_type": "real", "limit": 5}).json()
        res = design(test_bench()["G5"], 200_000, 7, preset="published")
        pts = res.stable_points("real")
        assert page["total"] == len(pts) and page["kp_from"] == res.selected["real"]
        assert page["columns"] == ["m", "zeta_cl", "omega_cl", "Kp", "Ki", "Kd"]
        assert page["items"] == pts[:5].tolist()
        nxt = c.get(f"/v1/jobs/{jid}/points", params={"limit": 5, "offset": 5}).json()
        assert nxt["items"] == pts[5:10].tolist()
        other = c.get(
            f"/v1/jobs/{jid}/points",
            params={"pole_type": "complex", "kp_from": "s2", "limit": 100000},
        ).json()
        assert other["total"] == res.counts["complex", "s2"]
        text = c.get(f"/v1/jobs/{jid}/points", params={"format": "csv", "limit": 3})
        assert text.headers["content-type"].startswith("text/csv")
        rows = list(csv.reader(io.StringIO(text.text)))
        assert rows[0] == ["m", "zeta_cl", "omega_cl", "Kp", "Ki", "Kd"]
        assert [[float(x) for x in r] for r in rows[1:]] == pts[:3].tolist()
        assert c.get(f"/v1/jobs/{jid}/points", params={"kp_from": "s9"}).status_code == 422


def test_listing_filtering_cancelling_and_missing(database_url):
    with client_for(database_url) as c:
        small = c.post("/v1/jobs", json=SMALL).json()["id"]
        wait(c, small)
        big = c.post("/v1/jobs", json={**SMALL, "samples": 5_000_000}).json()["id"]
        cancelled = c.delete(f"/v1/jobs/{big}").json()
        assert cancelled["status"] == "cancelled"
        time.sleep(1.0)
        job = c.get(f"/v1/jobs/{big}").json()
        assert job["status"] == "cancelled" and job["progress"]["done"] < job["progress"]["total"]
        assert c.get(f"/v1/jobs/{big}/result").status_code == 409
        page = c.get("/v1/jobs").json()
        assert page["total"] == 2 and {j["id"] for j in page["items"]} == {small, big}
        only = c.get("/v1/jobs", params={"status": "succeeded"}).json()
        assert [j["id"] for j in only["items"]] == [small]
        assert c.get("/v1/jobs", params={"limit": 1, "offset": 1}).json()["items"][0]["id"] == small
        assert c.get("/v1/jobs/nope").status_code == 404
        assert c.get("/v1/jobs/nope/result").status_code == 404
        assert c.delete("/v1/jobs/nope").status_code == 404
        # deleting a finished job leaves it as it is
        assert c.delete(f"/v1/jobs/{small}").json()["status"] == "succeeded"


BAD = [
    ({"plant": {"K": -1, "L": -1, "T": 1, "zeta": 1}}, ["body", "plant", "L"]),
    ({"plant": {"K": 1, "L": 1, "T": 0, "zeta": 1}}, ["body", "plant", "T"]),
    ({"plant": {"K": 0, "L": 1, "T": 1, "zeta": 1}}, ["body", "plant", "K"]),
    ({"plant": {"name": "G10"}}, ["body", "plant", "name"]),
    ({"plant": {"name": "G1"}, "design_space": {"m": [5, 1]}}, ["body", "design_space", "m"]),
    ({"plant": {"name": "G1"}, "pole_types": ["imaginary"]}, ["body", "pole_types", 0]),
    ({"plant": {"name": "G1"}, "samples": 0}, ["body", "samples"]),
    ({"plant": {"name": "G1"}, "samples": 10**9}, ["body", "samples"]),
    ({"plant": {"name": "G1"}, "kp_from": ["s9"]}, ["body"]),
    ({"plant": {"name": "G1"}, "extra": 1}, ["body", "extra"]),
]


@pytest.mark.parametrize("body, loc", BAD)
def test_bad_input_is_422_naming_the_field(sqlite_url, body, loc):
    with client_for(sqlite_url, max_samples=10**8) as c:
        r = c.post("/v1/jobs", json=body)
        assert r.status_code == 422, r.text
        assert any(d["loc"][: len(loc)] == loc for d in r.json()["detail"]), r.json()


@pytest.mark.parametrize(
    "raw",
    [
        b'{"plant": {"K": NaN, "L": 1, "T": 1, "zeta": 1}}',
        b"{bad",
        b'{"plant": {"name": "G1"}, "design_space": {"m": [NaN, 1]}}',
    ],
)
def test_non_finite_and_malformed_json_are_422(sqlite_url, raw):
    with client_for(sqlite_url) as c:
        r = c.post("/v1/jobs", content=raw, headers={"content-type": "application/json"})
        assert r.status_code == 422


@pytest.fixture
def sqlite_url(tmp_path):
    return f"sqlite:///{tmp_path / 'pidpole.db'}"


def test_api_keys_isolate_jobs(sqlite_url):
    with client_for(sqlite_url, api_keys="alpha,beta") as c:
        a, b = {"Authorization": "Bearer alpha"}, {"Authorization": "Bearer beta"}
        assert c.post("/v1/jobs", json=SMALL).status_code == 401
        assert c.get("/v1/jobs", headers={"Authorization": "Bearer nope"}).status_code == 401
        assert c.get("/v1/plants").status_code == 401
        jid = c.post("/v1/jobs", json=SMALL, headers=a).json()["id"]
        wait(c, jid, headers=a)
        assert c.get(f"/v1/jobs/{jid}", headers=b).status_code == 404
        assert c.get(f"/v1/jobs/{jid}/result", headers=b).status_code == 404
        assert c.delete(f"/v1/jobs/{jid}", headers=b).status_code == 404
        assert c.get("/v1/jobs", headers=b).json()["total"] == 0
        assert c.get("/v1/jobs", headers=a).json()["total"] == 1
        assert c.get(f"/v1/jobs/{jid}/result", headers=a).status_code == 200
        assert c.get("/healthz").status_code == 200  # health needs no key


def test_too_many_active_jobs_is_429(sqlite_url):
    with client_for(sqlite_url, max_active_jobs_per_key=2, embedded_workers=1) as c:
        big = {**SMALL, "samples": 3_000_000}
        ids = [c.post("/v1/jobs", json=big).json()["id"] for _ in range(2)]
        r = c.post("/v1/jobs", json=big)
        assert r.status_code == 429 and "Retry-After" in r.headers
        for jid in ids:
            c.delete(f"/v1/jobs/{jid}")
        assert c.post("/v1/jobs", json=SMALL).status_code == 202


def test_plants_evaluate_and_health(sqlite_url):
    with client_for(sqlite_url) as c:
        plants = c.get("/v1/plants").json()
        assert [p["name"] for p in plants] == [f"G{i}" for i in range(1, 10)]
        ev = c.post(
            "/v1/evaluate",
            json={"plant": {"name": "G1"}, "gains": {"Kp": 1.2, "Ki": 0.5, "Kd": 4.5}},
        ).json()
        assert ev["stable"] and ev["exact"]["Gm"] == pytest.approx(3.141592653589793, rel=1e-9)
        unstable = c.post(
            "/v1/evaluate", json={"plant": {"name": "G8"}, "gains": {"Kp": 5, "Ki": 1, "Kd": 2}}
        ).json()
        assert unstable["stable"] is False and unstable["Ms"] is None
        bad = c.post("/v1/evaluate", json={"plant": {"name": "G1"}, "gains": {"Kp": 1}})
        assert bad.status_code == 422
        assert c.get("/healthz").json() == {"status": "ok"}
        ready = c.get("/readyz").json()
        assert ready["status"] == "ready" and ready["mode"] == "embedded"


def test_unfinished_jobs_resume_after_a_restart(sqlite_url):
    with client_for(sqlite_url, embedded_workers=1) as c:
        jid = c.post("/v1/jobs", json={**SMALL, "samples": 2_000_000}).json()["id"]
    # the first process is gone (its pool was shut down mid-job); a new one picks the job up
    with client_for(sqlite_url) as c:
        job = wait(c, jid)
        assert job["status"] == "succeeded"
        result = c.get(f"/v1/jobs/{jid}/result").json()
    lib = jsonable(design(test_bench()["G5"], 2_000_000, 7, preset="published").to_dict())
    assert without_timing(result) == without_timing(lib)


def test_clients_see_only_the_documented_statuses(sqlite_url):
    from pidpole.services.db import session_scope
    from pidpole.services.models import Job

    with client_for(sqlite_url) as c:
        jid = c.post("/v1/jobs", json=SMALL).json()["id"]
        wait(c, jid)
        with session_scope(sqlite_url) as s:  # pretend the job is in its reduction step
            s.get(Job, jid).status = "reducing"
        assert c.get(f"/v1/jobs/{jid}").json()["status"] == "running"
        early = c.get(f"/v1/jobs/{jid}/result")  # the 409 names the status clients know
        assert early.status_code == 409 and early.json()["detail"] == "job is running"
        assert c.get("/v1/jobs", params={"status": "running"}).json()["total"] == 1
        assert c.get("/v1/jobs", params={"status": "reducing"}).status_code == 422


def test_a_job_cancelled_while_its_last_shard_computes_stays_cancelled(sqlite_url, monkeypatch):
    import pidpole.services.jobs as jobs
    import pidpole.services.steps as steps
    from pidpole.services.db import session_scope
    from pidpole.services.migrate import upgrade
    from pidpole.services.models import Job
    from pidpole.services.schemas import JobIn

    upgrade(sqlite_url)
    with session_scope(sqlite_url) as s:
        job = jobs.create_job(s, JobIn.model_validate({**SMALL, "samples": 1000}), None, 65536)
        jid = job.id
    real = steps.sample_blocks

    def compute_then_cancel(*args, **kwargs):
        out = real(*args, **kwargs)
        with session_scope(sqlite_url) as s:  # the user cancels while the shard computes
            job = s.get(Job, jid)
            assert job is not None
            jobs.cancel_job(s, job)
        return out

    monkeypatch.setattr(steps, "sample_blocks", compute_then_cancel)
    assert steps.sample_shard(sqlite_url, jid, 0) is False  # the last shard claims no reduction
    dispatched = []
    assert steps.reduce_job(sqlite_url, jid, lambda *args: dispatched.append(args)) is False
    assert dispatched == []  # a cancelled job plans nothing
    with session_scope(sqlite_url) as s:
        ended = s.get(Job, jid)
        assert ended is not None and ended.status == "cancelled" and ended.result is None


@pytest.mark.parametrize("plant, multimodal", [("G9", False), ("G7", True)])
def test_reduction_steps_by_hand_redeliveries_and_the_multimodal_fallback(
    sqlite_url, monkeypatch, plant, multimodal
):
    """Each step of a job run by hand, each delivered twice: a step that finds its work done
    asks for the next step again, nothing is stored twice, and the result equals the CLI's.
    G7's complex set is multimodal once the silhouette threshold is 0.6 (its k = 2 score is
    ~0.65): the final step then regenerates every point from the stored masks."""
    import pidpole.services.jobs as jobs
    import pidpole.services.steps as steps
    import pidpole_core.tuning.centroid as centroid
    from pidpole.services.db import session_scope
    from pidpole.services.migrate import upgrade
    from pidpole.services.models import Job, Result, Shard
    from pidpole.services.schemas import JobIn

    if multimodal:
        monkeypatch.setattr(centroid, "SILHOUETTE_THRESHOLD", 0.6)
    samples = 3 * 65536 + 9
    body = {"plant": {"name": plant}, "samples": samples, "seed": 5, "preset": "published"}
    upgrade(sqlite_url)
    with session_scope(sqlite_url) as s:
        jid = jobs.create_job(s, JobIn.model_validate(body), None, 65536).id
    assert [steps.sample_shard(sqlite_url, jid, i) for i in range(4)] == [False] * 3 + [True]
    assert steps.sample_shard(sqlite_url, jid, 1) is True  # redelivered while no plan: dispatch
    asked = []
    assert steps.reduce_job(sqlite_url, jid, lambda j, todo: asked.append(list(todo))) is False
    assert steps.reduce_job(sqlite_url, jid, lambda j, todo: asked.append(list(todo))) is False
    assert asked == [[0, 1, 2, 3]] * 2
    assert [steps.summarise_shard(sqlite_url, jid, i) for i in (2, 0, 3)] == [False] * 3
    assert steps.summarise_shard(sqlite_url, jid, 2) is False  # not the last: nothing to send
    assert steps.summarise_shard(sqlite_url, jid, 1) is True
    assert steps.summarise_shard(sqlite_url, jid, 1) is True  # redelivered, no result yet
    with session_scope(sqlite_url) as s:
        assert s.get(Job, jid).status == "reducing"
    assert steps.reduce_job(sqlite_url, jid, lambda *a: pytest.fail("nothing to dispatch"))
    assert steps.reduce_job(sqlite_url, jid, lambda *a: pytest.fail("nothing to dispatch"))
    assert steps.summarise_shard(sqlite_url, jid, 1) is False  # finished
    with session_scope(sqlite_url) as s:
        assert s.query(Result).filter_by(job_id=jid).count() == 1
        assert s.query(Shard).filter_by(job_id=jid).count() == 4
        doc = s.get(Job, jid).result.document
    expected = design(test_bench()[plant], samples, 5, preset="published")
    got, want = dict(doc), jsonable(expected.to_dict())
    got.pop("timing"), want.pop("timing")
    assert got == want
    assert (doc["robust"]["complex"]["modality"]["k"] > 1) is multimodal


def _step_data(plant, n=400, seed=0):
    import numpy as np

    from pidpole_core.plants.identification import simulate

    t = np.linspace(0.0, 40.0, n)
    u = np.where(t >= 2.0, 1.0, 0.0)
    y = simulate(plant, t, u) + np.random.default_rng(seed).normal(0.0, 0.002, n)
    return t, u, y


def test_identify_json_and_csv_give_the_library_document(sqlite_url):
    from pidpole_core.plants.identification import identify

    t, u, y = _step_data(test_bench()["G2"])
    want = jsonable(identify(t, u, y).to_dict())
    with client_for(sqlite_url) as c:
        r = c.post("/v1/identify", json={"t": t.tolist(), "u": u.tolist(), "y": y.tolist()})
        assert r.status_code == 200, r.text
        assert r.json() == want
        rows = zip(t.tolist(), u.tolist(), y.tolist(), strict=True)
        csv_body = "time,cv,pv\n" + "".join(f"{a!r},{b!r},{v!r}\n" for a, b, v in rows)
        r = c.post(
            "/v1/identify?time=time&input=cv&output=pv",
            content=csv_body,
            headers={"Content-Type": "text/csv"},
        )
        assert r.status_code == 200, r.text
        assert r.json() == want
        # the identified plant is a job's plant as it stands
        job = c.post("/v1/jobs", json={"plant": r.json()["plant"], "samples": 1000})
        assert job.status_code == 202, job.text
        bad = c.post("/v1/identify?time=time&input=cv&output=nope", content=csv_body,
                     headers={"Content-Type": "text/csv"})  # fmt: skip
    # the fit in a pool process (the default) or in a thread of the API: the same answers
    with client_for(sqlite_url, fit_processes=0) as c:
        threaded = c.post("/v1/identify?time=time&input=cv&output=pv", content=csv_body,
                          headers={"Content-Type": "text/csv"})  # fmt: skip
        assert threaded.json() == want
        again = c.post("/v1/identify?time=time&input=cv&output=nope", content=csv_body,
                       headers={"Content-Type": "text/csv"})  # fmt: skip
    assert bad.status_code == again.status_code == 422 and bad.json() == again.json()
    assert bad.json()["detail"][0]["loc"][:2] == ["query", "output"]


def test_identify_bad_data_is_422_naming_the_field_and_too_many_rows_413(sqlite_url):
    with client_for(sqlite_url, max_identify_rows=50) as c:
        flat = {"t": list(range(12)), "u": [1.0] * 12, "y": [0.0] * 12}
        r = c.post("/v1/identify", json=flat)
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "u"]
        r = c.post("/v1/identify", json={"t": [0, 1], "u": [0, 1]})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "y"]
        r = c.post("/v1/identify", json={k: list(range(60)) for k in ("t", "u", "y")})
        assert r.status_code == 413
        r = c.post(
            "/v1/identify", content="t,u,y\n0,0,zero\n", headers={"Content-Type": "text/csv"}
        )
        detail = r.json()["detail"][0]
        assert r.status_code == 422 and detail["loc"] == ["query", "output"]
        assert detail["msg"] == "y, line 2: 'zero' is not a finite number"
        r = c.post(
            "/v1/identify?time=Time",
            content="t,u,y\n0,0,0\n",
            headers={"Content-Type": "text/csv"},
        )
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "time"]
        r = c.post(
            "/v1/identify?delimiter=pipe", content="t,u,y\n", headers={"Content-Type": "text/csv"}
        )
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "delimiter"]
        r = c.post(
            "/v1/identify", content=b"{not json", headers={"Content-Type": "application/json"}
        )
        assert r.status_code == 422
        # what a browser sends cross-site without a preflight is not taken as JSON (issue 26)
        for kind in ("text/plain", "application/x-www-form-urlencoded", "multipart/form-data"):
            r = c.post("/v1/identify", content=b'{"t": [0]}', headers={"Content-Type": kind})
            assert r.status_code == 415 and "application/json or text/csv" in r.json()["detail"]


def test_convert_route_equals_the_library(sqlite_url):
    from pidpole_core.implement.forms import convert

    body = {"gains": {"Kp": 2.0, "Ki": 0.5, "Kd": 1.0}, "filter_n": 10, "ts": 0.1}
    with client_for(sqlite_url) as c:
        r = c.post("/v1/convert", json=body)
        assert r.status_code == 200, r.text
        assert r.json() == jsonable(convert(2.0, 0.5, 1.0, N=10, Ts=0.1))
        r = c.post("/v1/convert", json={"gains": {"Kp": 0.0, "Ki": 1.0, "Kd": 1.0}})
        assert r.status_code == 422 and "Kp != 0" in r.json()["detail"][0]["msg"]
        r = c.post("/v1/convert", json={**body, "filter_tf": 0.1})
        assert r.status_code == 422
        r = c.post("/v1/convert", json={**body, "ts": 0})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "ts"]
        # coefficients that overflow are refused, never answered as nulls (once a 200)
        r = c.post("/v1/convert", json={**body, "ts": 1e300})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "ts"]
        assert "non-finite" in r.json()["detail"][0]["msg"]


def test_export_route_gives_the_librarys_code_in_each_format(sqlite_url):
    from pidpole_core.implement.export import DiscretePid, export_code

    body = {"gains": {"Kp": 2.0, "Ki": 0.5, "Kd": 1.0}, "filter_n": 10, "ts": 0.1,
            "u_limits": [-1, 1], "anti_windup": "conditional", "plant": "G5"}  # fmt: skip
    pid = DiscretePid.design((2.0, 0.5, 1.0), Ts=0.1, N=10, u_limits=(-1, 1),
                             anti_windup="conditional")  # fmt: skip
    with client_for(sqlite_url) as c:
        for fmt_, media in (("c", "text/x-c"), ("st", "text/plain"), ("python", "text/x-python")):
            r = c.post("/v1/export", json={**body, "format": fmt_})
            assert r.status_code == 200, r.text
            assert r.headers["content-type"].startswith(media)
            want = export_code(pid, fmt_, plant="G5", command="POST /v1/export")
            assert r.text == want
        namespace: dict = {}
        exec(c.post("/v1/export", json={**body, "format": "python"}).text, namespace)
        assert namespace["PidpolePid"]().step(1.0, 0.0) == pid.step(pid.initial_state(), 1.0, 0.0)
        bad = c.post("/v1/export", json={**body, "filter_n": None, "discretization": "forward"})
        assert bad.status_code == 422 and "filter" in bad.json()["detail"][0]["msg"]
        bad = c.post("/v1/export", json={**body, "u_limits": [1, -1]})
        assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "u_limits"]
        assert c.post("/v1/export", json={**body, "ts": 0}).status_code == 422
        # convert's fields too, and the code's name
        named = {**body, "name": "tic101", "units": "min", "proportional_band": True}
        r = c.post("/v1/export", json=named)
        assert r.status_code == 200 and r.text == export_code(
            pid, "c", plant="G5", command="POST /v1/export", name="tic101", units="min",
            proportional_band=True)  # fmt: skip
        assert "tic101_step" in r.text and "PB = 50.0 %" in r.text
        for name in ("1 bad", "int", "a__b", "pid_", "main", "u"):  # reserved in C, ST or Python
            bad = c.post("/v1/export", json={**body, "name": name})
            assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "name"]
        bad = c.post("/v1/export", json={**body, "anti_windup": "back-calculation",
                                          "tracking_time": 0.01})  # fmt: skip
        assert bad.status_code == 422
        assert bad.json()["detail"][0]["loc"] == ["body", "tracking_time"], bad.json()


def test_a_job_designed_to_a_robustness_target_equals_the_library(sqlite_url):
    body = {**SMALL, "max_ms": 1.6, "min_pm": 40.0}
    with client_for(sqlite_url) as c:
        r = c.post("/v1/jobs", json=body)
        assert r.status_code == 202, r.text
        assert wait(c, r.json()["id"])["status"] == "succeeded"
        doc = c.get(f"/v1/jobs/{r.json()['id']}/result").json()
        bad = c.post("/v1/jobs", json={**SMALL, "max_ms": 0.9})
        assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "max_ms"]
    lib = design(test_bench()["G5"], 200_000, 7, preset="published", max_ms=1.6, min_pm=40.0)
    assert without_timing(doc) == without_timing(jsonable(lib.to_dict()))
    assert doc["max_ms"] == 1.6 and doc["min_pm"] == 40.0


def test_evaluate_with_a_derivative_filter(sqlite_url):
    from pidpole_core import evaluate

    body = {"plant": {"name": "G5"}, "gains": {"Kp": 0.5, "Ki": 0.3, "Kd": 0.8}, "filter_tf": 0.1}
    with client_for(sqlite_url) as c:
        r = c.post("/v1/evaluate", json=body)
        assert r.status_code == 200, r.text
        assert r.json() == jsonable(evaluate(test_bench()["G5"], (0.5, 0.3, 0.8), Tf=0.1).to_dict())
        both = c.post("/v1/evaluate", json={**body, "filter_n": 10})
        assert both.status_code == 422 and "not both" in both.json()["detail"][0]["msg"]


def test_fit_rules_route_equals_the_library(sqlite_url):
    from pidpole_core.studies.rules import rules_document

    bench = test_bench()
    designs = [
        {"plant": {"name": n}, "Kp": 0.5 + 0.1 * k, "Ki": 0.2 + 0.01 * k, "Kd": 1.0 + 0.05 * k * k}
        for k, n in enumerate(bench)
    ]
    with client_for(sqlite_url) as c:
        r = c.post("/v1/rules/fit", json={"designs": designs, "scaling": "K"})
        assert r.status_code == 200, r.text
        pairs = [
            (bench[str(d["plant"]["name"])], {g: float(d[g]) for g in ("Kp", "Ki", "Kd")})  # type: ignore[arg-type]
            for d in designs
        ]
        assert r.json() == jsonable(rules_document(pairs, "K", "auto"))
        few = c.post("/v1/rules/fit", json={"designs": designs[:2], "terms": "stated"})
        assert few.status_code == 422 and "too few plants" in few.json()["detail"][0]["msg"]
        bad = c.post("/v1/rules/fit", json={"designs": designs, "scaling": "T"})
        assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "scaling"]


def test_responses_route_gives_the_librarys_responses_beside_the_baselines(sqlite_url):
    from pidpole_core.analysis.timeresp import default_horizon, responses
    from pidpole_core.tuning.baselines import baseline_gains

    with client_for(sqlite_url) as c:
        jid = c.post("/v1/jobs", json=SMALL).json()["id"]
        wait(c, jid)
        doc = c.get(f"/v1/jobs/{jid}/result").json()
        r = c.get(f"/v1/jobs/{jid}/responses", params={"pole_type": "real", "points": 50}).json()
        assert c.get(f"/v1/jobs/{jid}/responses", params={"points": 1}).status_code == 422
    plant = test_bench()["G5"]
    robust = doc["robust"]["real"]
    gains = (robust["Kp"], robust["Ki"], robust["Kd"])
    assert list(r["controllers"]) == ["robust (real)", *baseline_gains(plant)]
    horizon = default_horizon(plant, gains)
    lib = responses(plant, gains, t_end=horizon)
    pick = [round(i) for i in np.linspace(0, len(lib.t) - 1, 50)]
    assert r["t"] == [float(lib.t[i]) for i in pick]
    assert r["controllers"]["robust (real)"]["setpoint_y"] == [
        float(lib.setpoint_y[i]) for i in pick
    ]


def test_identify_reads_a_log_as_loggers_write_it_and_its_model_designs(sqlite_url):
    # ';' between cells, decimal commas, ISO time stamps, and the step logged as two rows at
    # the first instant: the same model as the library's on the numbers
    from datetime import timedelta

    from pidpole_core.plants.identification import identify, simulate

    plant = test_bench()["G9"]
    t = np.arange(0.0, 60.0, 0.25)
    u = np.full(t.size, 2.0)
    y = simulate(plant, np.r_[-1.0, t], np.r_[0.0, u], y0=5.0)[1:]
    start = datetime(2026, 5, 4, 10, 0, 0)

    def row(a: float, b: float, c: float) -> str:
        stamp = (start + timedelta(seconds=float(a))).isoformat()
        return ";".join([stamp, *(repr(float(v)).replace(".", ",") for v in (b, c))])

    rows = [row(0.0, 0.0, y[0])] + [row(*v) for v in zip(t, u, y, strict=True)]
    text = "stamp;OP;PV\n" + "\n".join(rows) + "\n"
    want = jsonable(identify(t, u, y, initial_input=0.0).to_dict())
    with client_for(sqlite_url) as c:
        r = c.post(
            "/v1/identify?time=stamp&input=OP&output=PV",
            content=text,
            headers={"Content-Type": "text/csv"},
        )
        assert r.status_code == 200, r.text
        assert r.json() == want
        doc = r.json()
        # a model is submitted with its data's sample interval: a delay below half of it is
        # designed for as half of it, and the result says so
        model = {**doc["plant"], "L": 0.0, "sample_interval": doc["sample_interval"]}
        job = c.post("/v1/jobs", json={"plant": model, "samples": 2000, "seed": 1})
        assert job.status_code == 202, job.text
        done = wait_finished(c, f"/v1/jobs/{job.json()['id']}")
        assert done["status"] == "succeeded", done
        result = c.get(f"/v1/jobs/{job.json()['id']}/result").json()
        assert result["plant"]["L"] == pytest.approx(0.125)
        assert result["notes"] and "half the data's sample interval" in result["notes"][0]
        bad = c.post("/v1/jobs", json={"plant": {**doc["plant"], "L": 0.0}, "samples": 2000})
        assert bad.status_code == 422 and "min_delay" in bad.json()["detail"][0]["msg"]


def test_a_plant_carrying_its_first_order_model_gets_the_rules_on_it(sqlite_url):
    # Skogestad's E4 reduced: the SOPTD 1/((2s+1)(1.2s+1)) e^{-0.77s} and the original
    # plant's FOPTD (k 1, T 2.5, L 1.47); AMIGO by hand on the latter (Åström & Hägglund's
    # formulas), not on the SOPTD reduced a second time
    e4 = SOPTD.from_lags(1.0, 2.0, 1.2, 0.77)
    plant = {"K": e4.K, "L": e4.L, "T": e4.T, "zeta": e4.zeta}
    foptd = {"dc_gain": 1.0, "T": 2.5, "L": 1.47}
    body = {**SMALL, "plant": {**plant, "foptd": foptd}, "samples": 20_000}
    with client_for(sqlite_url) as c:
        jid = c.post("/v1/jobs", json=body).json()["id"]
        assert wait(c, jid)["status"] == "succeeded"
        doc = c.get(f"/v1/jobs/{jid}/result").json()
        r = c.get(f"/v1/jobs/{jid}/responses", params={"pole_type": "real", "points": 50}).json()
        bad = c.post("/v1/jobs", json={**body, "plant": {**plant, "foptd": {**foptd, "T": 0}}})
        assert bad.status_code == 422
        assert bad.json()["detail"][0]["loc"] == ["body", "plant", "foptd", "T"]
    Tf, Lf = 2.5, 1.47
    kc = 0.2 + 0.45 * Tf / Lf
    ti = Lf * (0.4 * Lf + 0.8 * Tf) / (Lf + 0.1 * Tf)
    assert doc["classical"]["AMIGO"]["gains"]["Kp"] == pytest.approx(kc, rel=1e-12)
    assert doc["classical"]["AMIGO"]["gains"]["Ki"] == pytest.approx(kc / ti, rel=1e-12)
    assert doc["plant"]["foptd"] == foptd
    lib = design(replace(e4, foptd=(1.0, 2.5, 1.47)), 20_000, 7, preset="published")
    assert without_timing(doc) == without_timing(jsonable(lib.to_dict()))
    assert "AMIGO" in r["controllers"]


def test_a_slow_plant_at_plant_scale_equals_the_library_and_absolute_is_noted(sqlite_url):
    slow = SOPTD.from_lags(1.0, 120.0, 30.0, L=15.0)
    plant = {"K": slow.K, "L": slow.L, "T": slow.T, "zeta": slow.zeta}
    body = {"plant": plant, "samples": 20_000, "seed": 3, "box_scale": "plant"}
    with client_for(sqlite_url) as c:
        ids = [
            c.post("/v1/jobs", json=b).json()["id"]
            for b in (body, {**body, "box_scale": "absolute"})
        ]
        docs = [c.get(f"/v1/jobs/{i}/result").json() for i in ids if wait(c, i)]
    lib = design(slow, 20_000, 3, box_scale="plant")
    assert without_timing(docs[0]) == without_timing(jsonable(lib.to_dict()))
    assert sum(docs[0]["counts"]["real"].values()) > 0
    assert any("--box-scale plant" in n for n in docs[1]["notes"])


def test_a_plant_given_by_its_parameters_takes_the_users_name(sqlite_url):
    plant = {"K": 1.0, "L": 1.0, "T": 1.0, "zeta": 1.0}
    with client_for(sqlite_url) as c:
        r = c.post("/v1/jobs", json={**SMALL, "plant": {**plant, "name": "  TIC-101\n jacket "}})
        assert r.status_code == 202, r.text
        assert r.json()["request"]["plant"]["name"] == "TIC-101 jacket"
        assert wait(c, r.json()["id"])["status"] == "succeeded"
        assert (
            c.get(f"/v1/jobs/{r.json()['id']}/result").json()["plant"]["name"] == "TIC-101 jacket"
        )
        # alone, a name is a bench plant's; part of the parameters is no plant
        alone = c.post("/v1/jobs", json={**SMALL, "plant": {"name": "TIC-101"}})
        assert alone.status_code == 422 and alone.json()["detail"][0]["loc"][:3] == [
            "body", "plant", "name"]  # fmt: skip
        part = c.post("/v1/jobs", json={**SMALL, "plant": {"name": "x", "K": 1.0}})
        assert part.status_code == 422
        # a bench plant's name on other parameters would mislead: refused
        bench = c.post("/v1/jobs", json={**SMALL, "plant": {**plant, "name": "g5"}})
        assert bench.status_code == 422 and "names a bench plant" in bench.text
        flipped = {**plant, "foptd": {"dc_gain": -1.0, "T": 1.0, "L": 1.0}}
        opposite = c.post("/v1/jobs", json={**SMALL, "plant": flipped})
        assert opposite.status_code == 422 and "plant's sign" in opposite.text
        twice = c.post(
            "/v1/studies", json={"plants": [{**plant, "name": "A"}, {**plant, "name": "A"}]}
        )
        assert twice.status_code == 422 and "A given more than once" in twice.text


def test_a_fit_process_that_dies_is_a_503_and_the_next_request_is_answered(sqlite_url):
    import os
    import signal

    t, u, y = _step_data(test_bench()["G2"])
    body = {"t": t.tolist(), "u": u.tolist(), "y": y.tolist()}
    with client_for(sqlite_url) as c:
        assert c.post("/v1/identify", json=body).status_code == 200
        pool = (
            c.app.state.offload._pool
        )  # the process that fitted it, killed as the OOM killer would
        for pid in list(pool._processes):
            os.kill(pid, signal.SIGKILL)
        time.sleep(0.5)
        dead = c.post("/v1/identify", json=body)
        assert dead.status_code == 503 and dead.headers["Retry-After"] == "1"
        again = c.post("/v1/identify", json=body)  # a new pool
        assert again.status_code == 200, again.text


def test_an_app_shut_down_is_collected_and_its_database_closed(sqlite_url, tmp_path):
    """The start-up's gc.freeze() pinned every earlier app's leftovers for good: in the test
    suite's process, which makes hundreds of apps, the SQLite files of the ones shut down
    stayed open past 1023 descriptors. Reference: the kernel's own list, /proc/self/fd."""

    def open_files() -> list[str]:
        names = []
        for fd in os.listdir("/proc/self/fd"):
            with contextlib.suppress(OSError):
                names.append(os.readlink(f"/proc/self/fd/{fd}"))
        return [n for n in names if n.startswith(str(tmp_path))]

    client = client_for(sqlite_url)
    with client as c:
        assert c.get("/healthz").status_code == 200
        assert open_files()  # the running app's connections (the check can see them)
    app = weakref.ref(client.app)
    del client, c
    gc.collect()
    assert app() is None
    assert open_files() == []
