"""``pidpole fleet`` (:mod:`pidpole_core.fleet`): a synthetic fleet of known plants (over- and
underdamped, both signs of gain, seconds to minutes, one or two steps, noise) with loops that
cannot be tuned among them (issue 29). The dc gain of every tunable loop is recovered, every
other loop says why, one bad loop never fails the fleet, and the document is the same for any
batch size, process count, file layout (contiguous, interleaved, a folder) and spill."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from pidpole_core import SOPTD
from pidpole_core.analysis.measures import evaluate
from pidpole_core.exceptions import DataError
from pidpole_core.fleet import fleet, read_folder, read_long
from pidpole_core.fleet.synthetic import synthetic_fleet, write_long

from ...helpers import external
from ..cli._run import assert_usage_error, run

OPTIONS = {"samples": 3000}


def without_timing(doc):
    return {k: v for k, v in doc.items() if k != "timing"}


@pytest.fixture(scope="module")
def synthetic():
    return synthetic_fleet(12, seed=4)  # loops 10 and 11 cannot be tuned... of 12: one


@pytest.fixture(scope="module")
def document(synthetic):
    return fleet([d for d, _ in synthetic], OPTIONS, batch=5)


def test_every_tunable_loops_dc_gain_is_recovered_and_the_others_say_why(synthetic, document):
    assert [d["loop"] for d in document["loops"]] == [d.loop for d, _ in synthetic]
    signs = set()
    for (data, truth), doc in zip(synthetic, document["loops"], strict=True):
        if "untunable" in truth:
            assert doc["controller"] is None and doc["reason_code"] == truth["untunable"], doc
            assert doc["reason"]
            continue
        assert doc["controller"] is not None, doc["reason"]
        assert doc["model"]["dc_gain"] == pytest.approx(truth["dc_gain"], rel=0.02)
        assert doc["model"]["plant"]["L"] == pytest.approx(truth["L"], rel=0.1, abs=data.t[1])
        signs.add(np.sign(truth["dc_gain"]))
        c = doc["controller"]
        # a reverse-acting loop's gains have the plant's sign; the measures reported are the
        # loop's own (evaluate on the identified plant with the reported gains)
        assert np.sign(c["gains"]["Kp"]) == np.sign(doc["model"]["dc_gain"])
        assert c["action"] == ("reverse" if truth["dc_gain"] < 0 else "direct")
        plant = SOPTD.from_dict(doc["model"]["plant"])
        ev = evaluate(plant, tuple(c["gains"][k] for k in ("Kp", "Ki", "Kd")))
        assert c["measures"]["Ms"] == pytest.approx(ev.exact["Ms"], rel=1e-9)
        assert c["measures"]["IAE_ld"] == pytest.approx(ev.measures["IAE_ld"], rel=1e-9)
        assert c["standard"]["Ti"] > 0 and c["standard"]["Td"] >= 0
        assert doc["baselines"]["SIMC"]["gains"] is not None
    assert signs == {-1.0, 1.0}
    s = document["summary"]
    assert s["loops"] == 12 and s["tuned"] == 11 and s["not_tuned"] == {"no_input_change": 1}
    assert s["ranking"][-1]["loop"] == "L00010"  # the untuned loop comes after the others


def test_the_document_is_the_same_for_every_batch_size(synthetic, document):
    again = fleet([d for d, _ in synthetic][:], OPTIONS, batch=1)
    assert without_timing(again) == without_timing(document)


def test_a_current_controller_that_is_too_aggressive_is_ranked_first(synthetic):
    loops = [d for d, _ in synthetic][:3]
    first = fleet(loops, OPTIONS)["loops"]
    simc = first[1]["baselines"]["SIMC"]["gains"]
    current = {loops[1].loop: [3 * simc["Kp"], 3 * simc["Ki"], 3 * simc["Kd"]]}
    doc = fleet(loops, OPTIONS, current=current)
    top = doc["summary"]["ranking"][0]
    assert top["loop"] == loops[1].loop and ("Ms" in top["why"] or "unstable" in top["why"])
    assert doc["loops"][1]["current"]["measures"]["Ms"] is None or (
        doc["loops"][1]["current"]["measures"]["Ms"] > 2
    )
    assert doc["summary"]["with_current"] == 1


def test_every_layout_of_the_logs_reads_the_same_loops(tmp_path, synthetic):
    loops = [d for d, _ in synthetic]
    write_long(tmp_path / "by_loop.csv", loops)
    write_long(tmp_path / "by_time.csv", loops, interleave=True)
    folder = tmp_path / "loops"
    folder.mkdir()
    for d in loops:
        write_long(folder / f"{d.loop}.csv", [d])
    layouts = [
        list(read_long(tmp_path / "by_loop.csv", loop="loop")),
        list(read_long(tmp_path / "by_time.csv", loop="loop")),
        list(read_long(tmp_path / "by_time.csv", loop=1, spill_bytes=2000)),  # spilled to disk
        [d for d in read_folder(folder, time="t", input="u", output="y")],
    ]
    for got in layouts:
        assert [d.loop for d in got] == [d.loop for d in loops]
        for a, b in zip(loops, got, strict=True):
            if a.t.size:
                assert np.array_equal(a.t, b.t) and np.array_equal(a.y, b.y), a.loop
            assert b.error is None or a.t.size < 10


def test_a_loggers_long_file_and_its_bad_rows():
    text = (
        "tag;time;out;meas\n"
        "A;2026-01-05T08:00:00;10,0;50,0\n" "B;2026-01-05T08:00:00;3;1\n"
        "A;2026-01-05T08:00:01;12,5;50,0\n" "B;2026-01-05T08:00:01;3;x\n"
        "A;2026-01-05T08:00:02;12,5;50,4\n"
    )  # fmt: skip
    got = list(read_long(io.StringIO(text), loop="tag", time="time", input="out", output="meas"))
    a, b = got
    assert a.t.tolist() == [0.0, 1.0, 2.0] and a.u.tolist() == [10.0, 12.5, 12.5]
    assert b.error is not None and "line 5" in b.error  # the file's line, not the loop's
    with pytest.raises(DataError, match="no loop id"):
        read_long(io.StringIO("loop,t,u,y\nA,0,0,0\n,1,1,1\n"), loop="loop")
    with pytest.raises(ValueError, match="no column"):
        read_long(io.StringIO("loop,t,u,y\nA,0,0,0\n"), loop="tag")


def test_the_command_line_gives_the_librarys_document_for_any_process_count(tmp_path, synthetic):
    loops = [d for d, _ in synthetic][:6]
    path = write_long(tmp_path / "fleet.csv", loops, interleave=True)
    args = ["fleet", str(path), "--loop", "loop", "--samples", "3000", "--batch", "2"]
    one = run(*args, "--json")
    assert one.returncode == 0, one.stderr
    two = run(*args, "--json", "--shards", "2", "--csv", str(tmp_path / "out.csv"))
    assert two.returncode == 0, two.stderr
    lib = json.loads(json.dumps(fleet(read_long(path, loop="loop"), OPTIONS)))
    doc1, doc2 = json.loads(one.stdout), json.loads(two.stdout)
    assert without_timing(doc1) == without_timing(doc2)
    assert without_timing(doc1)["loops"] == lib["loops"]
    assert without_timing(doc1)["summary"] == lib["summary"]
    rows = (tmp_path / "out.csv").read_text().splitlines()
    assert len(rows) == 7 and rows[0].startswith("loop,tuned,reason_code")
    text = run(*args)
    assert text.returncode == 0 and text.stdout.startswith("6 loops: 6 tuned")
    assert "tuning loops" in text.stderr or "6 loops to tune" in text.stderr
    assert_usage_error(run("fleet", str(path)), "--loop COL")
    assert_usage_error(run("fleet", str(path), "--loop", "tag"), "--loop no column 'tag'")
    assert_usage_error(run("fleet"), "give the loops")
    assert_usage_error(
        run("fleet", str(path), "--dir", str(tmp_path), "--loop", "loop"), "not both"
    )


def test_with_certify_each_controller_carries_its_certificate_over_the_intervals(synthetic):
    from pidpole_core.certify import Region, bound_sensitivity

    loops = [synthetic[0][0], synthetic[2][0]]  # a direct- and a reverse-acting loop
    docs = fleet(loops, {"samples": 2000, "certify": True})["loops"]
    assert [d["controller"]["action"] for d in docs] == ["direct", "reverse"]
    for doc in docs:
        cert = doc["controller"]["certificate"]
        region = Region.from_intervals(doc["model"]["structure"], doc["model"]["ci95"])
        for name, (lo, hi) in region.to_dict().items():
            assert cert["region"][name] == pytest.approx([lo, hi], rel=1e-12), name
        assert cert["certified"], cert
        # an independent proof over the loop's own region (its sign included) with the
        # certificate's gains: the mirror's certificate is the loop's
        gains = tuple(cert["gains"][k] for k in ("Kp", "Ki", "Kd"))
        again = bound_sensitivity(region, gains)
        assert np.sign(gains[0]) == np.sign(doc["model"]["dc_gain"])
        assert again.upper == pytest.approx(cert["ms_upper_bound"], rel=0.02)


def test_a_loop_the_computation_fails_on_is_one_reason_not_the_fleets_failure(synthetic):
    from pidpole_core.fleet.tune import tune_batch

    good, tiny = synthetic[0][0], synthetic[1][0]
    tiny = type(tiny)(tiny.loop, tiny.t, tiny.u, tiny.y * 1e-200, sample_interval=0.1)
    docs = tune_batch([good.to_dict(), tiny.to_dict()], {"samples": 2000})
    assert docs[0]["controller"] is not None
    assert docs[1]["controller"] is None and docs[1]["reason_code"] in (
        "tuning_failed", "fit_failed", "fit_too_poor", "no_controller"
    )  # fmt: skip
    assert docs[1]["reason"]


def test_a_windows_1252_byte_past_the_first_64_kib_and_a_spilled_form_feed(tmp_path):
    # review: the encoding was taken from the first 64 KiB and decoded with replacements (two
    # loops became one), and spilled rows were split at characters parse_log keeps
    rows = [f"TIC-{k},{t},{int(t > 5)},{t * 0.1}" for k in range(60) for t in range(80)]
    text = "loop,t,u,y\n" + "\n".join(rows) + "\nT\xb01,0,0,0\nT\xb51,0,0,0\n"
    path = tmp_path / "plant.csv"
    path.write_bytes(text.encode("cp1252"))
    assert path.stat().st_size > 1 << 16
    names = read_long(path, loop="loop").names
    assert names[-2:] == ["T°1", "Tµ1"]
    odd = "loop,t,u,y\n" + "".join(f"A,{t},{int(t > 2)},{t}\x0c\n" for t in range(12))
    held = list(read_long(io.StringIO(odd), loop="loop"))
    spilled = list(read_long(io.StringIO(odd), loop="loop", spill_bytes=10))
    assert (held[0].error is None) == (spilled[0].error is None)
    assert held[0].error == spilled[0].error


def _true_delay_ms(model, gains):
    """Ms of the loop with the exact delay on a dense frequency grid: numpy alone, an
    independent computation (no Padé, no pidpole measure)."""
    p = model["plant"]
    K, L, T, zeta = p["K"], p["L"], p["T"], p["zeta"]
    w = np.logspace(-4, 3, 400_000)
    s = 1j * w
    G = K * np.exp(-L * s) / (s**2 + 2 * zeta * s / T + 1 / T**2)  # SOPTD's convention
    C = gains["Kp"] + gains["Ki"] / s + gains["Kd"] * s
    return float(np.max(1 / np.abs(1 + C * G)))


def test_a_loop_no_robust_design_serves_gets_the_recommended_controller(tmp_path):
    # the GUNT trainer's log: on its FOPTD model (L/T ~ 0.1) the dominant-pole designs keep
    # Ms > 2; the loop's controller is then the one §20 recommends, within the target
    (tmp_path / "gunt.txt").symlink_to(external("jeancahu_GUNT.txt"))
    [loop] = fleet(read_folder(tmp_path), {"samples": 20000})["loops"]
    c = loop["controller"]
    assert c["source"] == loop["recommended"]["controller"]
    assert c["meets_target"] and _true_delay_ms(loop["model"], c["gains"]) <= 2.0 + 1e-3
    assert any("no robust design meets Ms <= 2" in w for w in loop["warnings"])
    assert abs(c["measures"]["Ms"] - _true_delay_ms(loop["model"], c["gains"])) < 1e-3
