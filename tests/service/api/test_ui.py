"""The browser page in a real browser: Debian's headless Chromium driven by Selenium through
Debian's chromedriver, against a live server (issue 16). Every page is kept as a screenshot in
``.artifacts/ui/`` (or ``$PIDPOLE_TEST_ARTIFACTS``), and no request leaves 127.0.0.1."""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

import httpx
import pytest

from pidpole.api.main import create_app
from pidpole.services.settings import Settings
from tests.helpers import external, require

from ..helpers import serve_live

ROOT = Path(__file__).resolve().parents[3]
ARTIFACTS = Path(os.environ.get("PIDPOLE_TEST_ARTIFACTS", ROOT / ".artifacts")) / "ui"
CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")


def _browser(width: int = 1280, height: int = 1000):
    require(
        CHROMIUM is not None and DRIVER is not None,
        "chromium and chromedriver are needed (scripts/setup-browser installs them)",
    )
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM or ""
    for flag in (
        "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--disable-dev-shm-usage", f"--user-data-dir={tempfile.mkdtemp(prefix='pidpole-ui-')}",
        # any host but the loopback fails to resolve: nothing can leave this machine
        "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1",
        f"--window-size={width},{height}",
    ):  # fmt: skip
        options.add_argument(flag)
    return webdriver.Chrome(service=Service(DRIVER or ""), options=options)


@pytest.fixture
def live(sqlite_url):
    settings = Settings(database_url=sqlite_url, broker_url="", shard_samples=65536)
    server, thread, base = serve_live(create_app(settings, migrate=True))
    try:
        yield base
    finally:
        server.should_exit = True
        thread.join(20)


@pytest.fixture
def browser():
    driver = _browser()
    try:
        yield driver
    finally:
        driver.quit()


def shot(driver, name: str) -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / f"{name}.png"
    driver.save_screenshot(str(path))
    print(f"screenshot: {path}")
    return path


def wait_for(driver, predicate, timeout: float = 60.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out; the page's state is {state(driver)}")


def state(driver) -> str | None:
    return driver.execute_script("return document.body.dataset.state || null")


def start_page(driver, base: str) -> None:
    driver.get(base + "/")
    wait_for(driver, lambda: state(driver) == "ready")


def type_into(driver, field: str, value: str) -> None:
    from selenium.webdriver.common.by import By

    box = driver.find_element(By.ID, field)
    box.clear()
    box.send_keys(value)


def only_loopback(driver, base: str) -> None:
    urls = driver.execute_script(
        "return [location.href, ...performance.getEntriesByType('resource').map(e => e.name)]"
    )
    assert urls and all(u.startswith(base) for u in urls), urls


def test_the_start_page_lists_the_bench_plants(live, browser):
    from selenium.webdriver.common.by import By

    browser.get(live + "/")
    wait_for(browser, lambda: state(browser) == "ready")
    options = [
        o.get_attribute("value") for o in browser.find_elements(By.CSS_SELECTOR, "#bench option")
    ]
    plants = [p["name"] for p in httpx.get(live + "/v1/plants").json()]
    assert options[1:] == plants
    assert browser.find_element(By.ID, "K").get_attribute("value") == "1"  # G5 chosen
    shot(browser, "start")
    only_loopback(browser, live)


def test_a_job_submitted_through_the_form_shows_the_apis_robust_gains(live, browser):
    from selenium.webdriver.common.by import By

    start_page(browser, live)
    type_into(browser, "samples", "30000")
    browser.find_element(By.ID, "submit").click()
    wait_for(browser, lambda: "/ui/jobs/" in browser.current_url)
    wait_for(browser, lambda: state(browser) == "succeeded", timeout=120)
    job_id = browser.current_url.rsplit("/", 1)[1]
    result = httpx.get(f"{live}/v1/jobs/{job_id}/result").json()
    rows = browser.find_elements(By.CSS_SELECTOR, "#robust tbody tr")
    assert len(rows) == len(result["pole_types"])
    for row in rows:
        cells = [c.text for c in row.find_elements(By.TAG_NAME, "td")]
        robust = result["robust"][cells[0]]
        assert cells[1] == result["selected"][cells[0]]
        for cell, key in zip(cells[2:5], ("Kp", "Ki", "Kd"), strict=True):
            assert float(cell) == pytest.approx(robust[key], rel=5e-4), (key, cell)
        assert int(cells[8]) == robust["n_stable"]
        assert cells[9] == "centroid"
    heading = browser.find_element(By.ID, "robust-heading").text
    assert heading == "Robust controllers (centroid of the stable samples)"
    # the stable region: three projections of the API's points
    wait_for(browser, lambda: len(browser.find_elements(By.CSS_SELECTOR, "#region svg")) == 3)
    dots = browser.find_elements(By.CSS_SELECTOR, "#region svg:first-child circle")
    page = httpx.get(f"{live}/v1/jobs/{job_id}/points", params={"pole_type": "real",
                                                               "limit": 3000}).json()  # fmt: skip
    assert len(dots) == len(page["items"])
    # the axes read the API's numbers: every tick label a number inside the data's range (an
    # exponent cut short, 3.82e-1 for 3.82e-10, falls outside it), at least three per axis
    first = browser.find_element(By.CSS_SELECTOR, "#region svg:first-child")
    kp = [row[3] for row in page["items"]]
    ki = [row[4] for row in page["items"]]
    for cls, values in (("tick-x", kp), ("tick-y", ki)):
        got = [float(t.text) for t in first.find_elements(By.CSS_SELECTOR, f"text.{cls}")]
        assert len(got) >= 3, (cls, got)
        span = max(values) - min(values)
        assert all(min(values) - 1e-3 * span <= v <= max(values) + 1e-3 * span for v in got)
    # the recommendation as the API gives it
    rec = result["recommended"]
    shown = browser.find_element(By.ID, "recommended-controller").text
    assert shown.startswith(rec["controller"] + ":"), shown
    assert f"Ms {rec['Ms']:.3g}" in shown, shown
    assert rec["reason"] in browser.find_element(By.ID, "recommended").text
    # the classical rules with the API's gains
    rules = browser.find_elements(By.CSS_SELECTOR, "#classical tbody tr")
    assert [r.find_element(By.TAG_NAME, "td").text for r in rules] == list(result["classical"])
    for r in rules:
        cells = [c.text for c in r.find_elements(By.TAG_NAME, "td")]
        gains = result["classical"][cells[0]]["gains"]
        assert float(cells[1]) == pytest.approx(gains["Kp"], rel=5e-4)
    # each robust controller as code: the page's download is the API's export
    link = browser.find_element(By.CSS_SELECTOR, 'a.export[data-format="python"][data-pole="real"]')
    link.click()
    wait_for(browser, lambda: browser.execute_script("return document.body.dataset.exported"))
    shown_code = browser.execute_script("return window.lastExport")
    ts = float(browser.find_element(By.ID, "export-ts").get_attribute("value"))
    robust = result["robust"]["real"]
    api_code = httpx.post(f"{live}/v1/export", json={
        "gains": {k: robust[k] for k in ("Kp", "Ki", "Kd")}, "ts": ts, "filter_n": 10,
        "format": "python", "plant": result["plant"]["name"]}).text  # fmt: skip
    assert shown_code == api_code and "class PidpolePid" in shown_code
    # C and ST of the real-pole controller, with limits, backward Euler and a name of one's own
    for field, value in (("export-lo", "-1"), ("export-hi", "2"), ("export-name", "tic101")):
        type_into(browser, field, value)
    browser.find_element(By.CSS_SELECTOR, "#export-method option[value=backward]").click()
    browser.find_element(By.CSS_SELECTOR, "#export-aw option[value=conditional]").click()
    for fmt_, marker in (("c", "tic101_step"), ("st", "FUNCTION_BLOCK TIC101")):
        browser.execute_script("document.body.dataset.exported = ''")
        browser.find_element(
            By.CSS_SELECTOR, f'a.export[data-format="{fmt_}"][data-pole="real"]'
        ).click()
        wait_for(browser, lambda: browser.execute_script("return document.body.dataset.exported"))
        shown_code = browser.execute_script("return window.lastExport")
        c = result["robust"]["real"]
        api_code = httpx.post(f"{live}/v1/export", json={
            "gains": {k: c[k] for k in ("Kp", "Ki", "Kd")}, "ts": ts, "filter_n": 10,
            "format": fmt_, "plant": result["plant"]["name"], "discretization": "backward",
            "anti_windup": "conditional", "u_limits": [-1, 2], "name": "tic101"}).text  # fmt: skip
        assert shown_code == api_code and marker in shown_code, shown_code[:300]
    # the CSV link says how many rows it gives
    assert "rows" in browser.find_element(By.ID, "csv-cap").text
    # the responses: the robust controller beside SIMC, SIMC-PI, AMIGO and IMC
    plots = wait_for(browser, lambda: browser.find_elements(By.CSS_SELECTOR, "#responses svg"))
    assert len(plots) == 2
    for svg in plots:
        assert len(svg.find_elements(By.TAG_NAME, "path")) == 5
        labels = [t.text for t in svg.find_elements(By.TAG_NAME, "text")]
        assert {"robust (real)", "SIMC", "SIMC-PI", "AMIGO", "IMC"} <= set(labels)
    browser.execute_script("document.getElementById('responses').scrollIntoView()")
    shot(browser, "job-responses")
    browser.execute_script("window.scrollTo(0, 0)")
    shot(browser, "job-result")
    only_loopback(browser, live)
    browser.get(f"{live}/ui/jobs/{job_id}")  # the address is shareable: a reload shows it again
    wait_for(browser, lambda: state(browser) == "succeeded")


def test_a_bad_input_shows_the_apis_message_beside_the_field(live, browser):
    from selenium.webdriver.common.by import By

    start_page(browser, live)
    type_into(browser, "samples", "0")
    browser.find_element(By.ID, "submit").click()
    error = wait_for(browser, lambda: browser.find_element(By.ID, "design-error").text)
    api = httpx.post(live + "/v1/jobs", json={"plant": {"name": "G5"}, "samples": 0}).json()
    assert api["detail"][0]["msg"] in error and "samples" in error
    browser.find_element(By.ID, "bench").send_keys("(enter parameters)")
    for field, value in (("K", "1"), ("L", "-1"), ("T", "1"), ("zeta", "1"), ("samples", "1000")):
        type_into(browser, field, value)
    browser.find_element(By.ID, "submit").click()
    plant_error = wait_for(browser, lambda: browser.find_element(By.ID, "plant-error").text)
    assert "L" in plant_error and "greater than or equal" in plant_error
    assert "/ui/jobs/" not in browser.current_url
    shot(browser, "bad-input")


def test_a_step_test_pasted_as_csv_is_identified(live, browser):
    from selenium.webdriver.common.by import By

    csv = (ROOT / "docs" / "examples" / "steptest.csv").read_text()
    start_page(browser, live)
    browser.find_element(By.CSS_SELECTOR, "#identify-box summary").click()
    browser.execute_script("document.getElementById('csv').value = arguments[0]", csv)
    for field, value in (("col-t", "time_s"), ("col-u", "CV"), ("col-y", "PV")):
        type_into(browser, field, value)
    browser.find_element(By.ID, "identify").click()
    wait_for(browser, lambda: browser.find_elements(By.CSS_SELECTOR, "#identify-result svg"))
    api = httpx.post(
        live + "/v1/identify",
        params={"time": "time_s", "input": "CV", "output": "PV"},
        content=csv,
        headers={"content-type": "text/csv"},
    ).json()
    for key in ("K", "L", "T", "zeta"):
        shown = float(browser.find_element(By.ID, key).get_attribute("value"))
        assert shown == pytest.approx(api["plant"][key], rel=1e-12)
    shot(browser, "identified")


def test_an_identified_model_is_certified_over_its_intervals_from_the_page(live, browser):
    from selenium.webdriver.common.by import By

    csv = (ROOT / "docs" / "examples" / "steptest.csv").read_text()
    start_page(browser, live)
    browser.find_element(By.CSS_SELECTOR, "#identify-box summary").click()
    browser.execute_script("document.getElementById('csv').value = arguments[0]", csv)
    for field, value in (("col-t", "time_s"), ("col-u", "CV"), ("col-y", "PV")):
        type_into(browser, field, value)
    browser.find_element(By.ID, "identify").click()
    wait_for(browser, lambda: browser.find_elements(By.ID, "certify-ci95"))
    browser.find_element(By.ID, "certify-ci95").click()
    # read in one script: the page navigates to the run's own page, and an element found on
    # the old one goes stale
    wait_for(browser, lambda: state(browser) in ("succeeded", "failed"), timeout=180)
    assert state(browser) == "succeeded"
    run_id = browser.current_url.rstrip("/").rsplit("/", 1)[-1]
    doc = httpx.get(f"{live}/v1/certifications/{run_id}/result").json()
    # the certification is over the box of identify's 95 % intervals, of the model it fitted
    columns = {"time": "time_s", "input": "CV", "output": "PV"}
    model = httpx.post(live + "/v1/identify", params=columns, content=csv,
                       headers={"content-type": "text/csv"}).json()  # fmt: skip
    from pidpole_core.certify import Region

    box = Region.from_intervals(model["structure"], model["ci95"]).to_dict()
    assert doc["region"] == box
    verdict = browser.find_element(By.ID, "cert-verdict").text
    assert verdict.startswith("CERTIFIED" if doc["certified"] else "NOT CERTIFIED"), verdict
    first = browser.find_elements(By.CSS_SELECTOR, "#cert-controllers tbody tr")[0]
    cells = [c.text for c in first.find_elements(By.TAG_NAME, "td")]
    assert cells[0] == "certified"
    assert float(cells[1]) == pytest.approx(doc["gains"]["Kp"], rel=1e-3)
    rules = browser.find_elements(By.CSS_SELECTOR, "#cert-controllers tbody tr")[1:]
    assert {r.find_elements(By.TAG_NAME, "td")[0].text for r in rules} == set(doc["classical"])
    shot(browser, "certification")


def test_a_named_plant_designed_to_a_target_says_kept_and_its_tiny_gains_keep_their_exponents(
    live, browser
):
    from selenium.webdriver.common.by import By

    # K 1e9 on G5's lags: the gains are G5's over 1e9, Ki ~ 3e-10, so every tick has an exponent
    start_page(browser, live)
    browser.find_element(By.CSS_SELECTOR, "#bench option[value='']").click()
    for field, value in (("K", "1e9"), ("L", "1"), ("T", "1"), ("zeta", "1"),
                         ("plant-name", "TIC-101 jacket"), ("samples", "50000"),
                         ("max_ms", "1.6")):  # fmt: skip
        type_into(browser, field, value)
    browser.find_element(By.ID, "submit").click()
    wait_for(browser, lambda: "/ui/jobs/" in browser.current_url)
    wait_for(browser, lambda: state(browser) == "succeeded", timeout=120)
    job_id = browser.current_url.rsplit("/", 1)[1]
    result = httpx.get(f"{live}/v1/jobs/{job_id}/result").json()
    assert result["plant"]["name"] == "TIC-101 jacket" and result["max_ms"] == 1.6
    assert browser.find_element(By.ID, "job-title").text.startswith(
        f"Job {job_id[:8]}: TIC-101 jacket (plant K 1e+9"
    )
    heading = browser.find_element(By.ID, "robust-heading").text
    assert "samples kept by Ms ≤ 1.6 with the true delay" in heading, heading
    assert browser.find_element(By.ID, "robust-count").text == "kept samples"
    for row in browser.find_elements(By.CSS_SELECTOR, "#robust tbody tr"):
        cells = [c.text for c in row.find_elements(By.TAG_NAME, "td")]
        robust = result["robust"][cells[0]]
        if robust is None:
            continue
        assert float(cells[3]) == pytest.approx(robust["Ki"], rel=5e-4)  # e.g. 3.0976e-10
        assert "e-10" in cells[3] or "e-9" in cells[3] or "e-11" in cells[3], cells[3]
        want = "centroid" if robust["robust_source"] == "centroid" else "kept point nearest"
        assert cells[9].startswith(want)
    wait_for(browser, lambda: len(browser.find_elements(By.CSS_SELECTOR, "#region svg")) == 3)
    caption = browser.find_element(By.ID, "region-caption").text
    assert "samples kept by Ms ≤ 1.6; ★ the robust controller" in caption, caption
    # every tick label inside its figure, and a number inside the data's range
    page = httpx.get(f"{live}/v1/jobs/{job_id}/points", params={"pole_type": "real",
                                                               "limit": 3000}).json()  # fmt: skip
    ki = [row[4] for row in page["items"]]
    first = browser.find_element(By.CSS_SELECTOR, "#region svg:first-child")
    ticks = [float(t.text) for t in first.find_elements(By.CSS_SELECTOR, "text.tick-y")]
    span = max(ki) - min(ki)
    assert len(ticks) >= 3 and all(min(ki) - 1e-3 * span <= v <= max(ki) + 1e-3 * span
                                   for v in ticks), ticks  # fmt: skip
    outside = browser.execute_script("""
        const out = [];
        for (const svg of document.querySelectorAll('#region svg')) {
          const box = svg.getBoundingClientRect();
          for (const t of svg.querySelectorAll('text')) {
            const r = t.getBoundingClientRect();
            if (r.left < box.left - 0.5 || r.right > box.right + 0.5) out.push(t.textContent);
          }
        }
        return out;""")
    assert outside == [], outside
    shot(browser, "named-target")


def test_a_fleet_submitted_from_the_page_is_a_sortable_table_of_its_loops(live, browser, tmp_path):
    from selenium.webdriver.common.by import By

    from pidpole_core.fleet.synthetic import synthetic_fleet, write_long

    path = write_long(tmp_path / "plant.csv", [d for d, _ in synthetic_fleet(6, seed=2)])
    start_page(browser, live)
    browser.find_element(By.CSS_SELECTOR, "#fleet-box summary").click()
    browser.find_element(By.ID, "fleet-file").send_keys(str(path))
    browser.find_element(By.ID, "fleet-samples").clear()
    type_into(browser, "fleet-samples", "2000")
    browser.find_element(By.ID, "fleet-submit").click()
    # read in one script: the page navigates to the run's own page, and an element found on
    # the old one goes stale
    wait_for(browser, lambda: state(browser) in ("succeeded", "failed"), timeout=180)
    assert state(browser) == "succeeded"
    fleet_id = browser.current_url.rstrip("/").rsplit("/", 1)[-1]
    doc = httpx.get(f"{live}/v1/fleets/{fleet_id}/result").json()
    rows = browser.find_elements(By.CSS_SELECTOR, "#fleet-table tbody tr")
    assert [r.find_elements(By.TAG_NAME, "td")[0].text for r in rows] == [
        d["loop"] for d in doc["loops"]
    ]
    # the last two columns: the loop's controller and the one §20 recommends, as the API's
    assert [[c.text for c in r.find_elements(By.TAG_NAME, "td")[-2:]] for r in rows] == [
        [d["controller"]["source"], d["recommended"]["controller"]] for d in doc["loops"]
    ]
    # sorted by dc gain on a click of its heading, ascending; a second click descending
    heading = browser.find_element(By.CSS_SELECTOR, "#fleet-table th[data-key=dc_gain]")
    heading.click()
    shown = [r.find_elements(By.TAG_NAME, "td")[0].text for r in
             browser.find_elements(By.CSS_SELECTOR, "#fleet-table tbody tr")]  # fmt: skip
    by_gain = sorted(doc["loops"], key=lambda d: d["model"]["dc_gain"])
    assert shown == [d["loop"] for d in by_gain]
    assert heading.get_attribute("aria-sort") == "ascending"
    heading.click()
    assert heading.get_attribute("aria-sort") == "descending"
    browser.find_element(By.LINK_TEXT, doc["loops"][0]["loop"]).click()
    detail = browser.find_element(By.ID, "fleet-loop-detail").text
    assert detail.startswith(f"Loop {doc['loops'][0]['loop']}") and "controller" in detail
    assert doc["summary"]["tuned"] == 6
    shot(browser, "fleet")


def test_the_tclab_log_as_published_is_identified_on_the_page(live, browser):
    # the real heater log: its step written as two rows at t = 0, no measurable delay
    from selenium.webdriver.common.by import By

    log = external("kantor_step-test-data.csv").read_text()
    start_page(browser, live)
    browser.find_element(By.CSS_SELECTOR, "#identify-box summary").click()
    browser.execute_script("document.getElementById('csv').value = arguments[0]", log)
    for field, value in (("col-t", "Time"), ("col-u", "Q1"), ("col-y", "T1")):
        type_into(browser, field, value)
    browser.find_element(By.ID, "identify").click()
    wait_for(browser, lambda: browser.find_elements(By.CSS_SELECTOR, "#identify-result svg"))
    api = httpx.post(
        live + "/v1/identify",
        params={"time": "Time", "input": "Q1", "output": "T1"},
        content=log,
        headers={"content-type": "text/csv"},
    ).json()
    cells = {
        row.find_elements(By.TAG_NAME, "td")[0].text: row.find_elements(By.TAG_NAME, "td")[1].text
        for row in browser.find_elements(By.CSS_SELECTOR, "#identify-result tbody tr")
    }
    assert float(cells["dc gain"]) == pytest.approx(api["parameters"]["dc_gain"], rel=1e-3)
    assert float(cells["lag tau1"]) == pytest.approx(api["parameters"]["tau1"], rel=1e-3)
    warnings = [w.text for w in browser.find_elements(By.CSS_SELECTOR, "#identify-result .warning")]
    assert any(w.startswith("warning: no delay") for w in warnings), warnings
    shot(browser, "identified-tclab")


def test_with_api_keys_the_page_asks_for_one_and_sends_it(sqlite_url):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    settings = Settings(database_url=sqlite_url, broker_url="", api_keys="ui-key")
    server, thread, base = serve_live(create_app(settings, migrate=True))
    driver = _browser(390, 844)  # a phone's width
    try:
        driver.get(base + "/")
        error = wait_for(driver, lambda: driver.find_element(By.ID, "plant-error").text)
        assert "needs an API key" in error
        shot(driver, "needs-key-phone")
        driver.find_element(By.CSS_SELECTOR, "#key-box summary").click()
        key = driver.find_element(By.ID, "api-key")
        key.send_keys("ui-key", Keys.TAB)  # change: stored, the page reloads with it
        wait_for(driver, lambda: state(driver) == "ready")
        assert driver.find_element(By.ID, "plant-error").text == ""
        shot(driver, "start-phone")
        type_into(driver, "samples", "3000")
        driver.find_element(By.ID, "submit").click()
        wait_for(driver, lambda: state(driver) == "succeeded", timeout=120)
        shot(driver, "job-result-phone")
        # the result's link carries the key (a plain link could not): it opens the document
        driver.find_element(By.ID, "link-json").click()
        wait_for(driver, lambda: len(driver.window_handles) == 2)
        driver.switch_to.window(driver.window_handles[1])
        assert '"counts"' in wait_for(driver, lambda: driver.find_element(By.TAG_NAME, "body").text)
    finally:
        driver.quit()
        server.should_exit = True
        thread.join(20)


def test_a_studys_page_lists_its_designs_and_links_its_report(live, browser):
    from selenium.webdriver.common.by import By

    body = {"plants": [{"name": "G2"}, {"name": "G5"}], "samples": 2000,
            "robustness_plants": 10, "cost": False}  # fmt: skip
    study = httpx.post(live + "/v1/studies", json=body).json()
    start_page(browser, live)
    link = wait_for(browser, lambda: browser.find_elements(By.CSS_SELECTOR, "#studies a"))
    link[0].click()
    wait_for(browser, lambda: state(browser) == "succeeded", timeout=120)
    assert browser.current_url.endswith(f"/ui/studies/{study['id']}")
    rows = browser.find_elements(By.CSS_SELECTOR, "#study-jobs tbody tr")
    assert [r.find_elements(By.TAG_NAME, "td")[0].text for r in rows] == ["G2", "G5"]
    links = [
        a.get_attribute("href") for a in browser.find_elements(By.CSS_SELECTOR, "#study-jobs a")
    ]
    assert links == [f"{live}/ui/jobs/{study['jobs'][p]}" for p in ("G2", "G5")]
    report = browser.find_element(By.ID, "study-report").get_attribute("href")
    assert report == f"{live}/v1/studies/{study['id']}/report"
    assert httpx.get(report).status_code == 200
    # the study's results on the page, with the API's numbers
    doc = httpx.get(f"{live}/v1/studies/{study['id']}/result").json()
    shown = {}
    for r in browser.find_elements(By.CSS_SELECTOR, "#study-robust tbody tr"):
        cells = [c.text for c in r.find_elements(By.TAG_NAME, "td")]
        shown[cells[0], cells[1]] = cells
    for plant, d in doc["designs"].items():
        for pt in d["pole_types"]:
            if d["robust"][pt] is not None:
                assert float(shown[plant, pt][2]) == pytest.approx(d["robust"][pt]["Kp"], rel=5e-4)
    n_rules = sum(len(g) for g in doc["tuning_rules"].values())
    rule_rows = browser.find_elements(By.CSS_SELECTOR, "#study-rules tbody tr")
    assert len(rule_rows) == n_rules
    # two plants are too few for a rule: the page says so, as the document does
    assert doc["tuning_rules"]["real"]["Kp"]["error"] in [r.text for r in rule_rows][3]
    tests = browser.find_elements(By.CSS_SELECTOR, "#study-tests tbody tr")
    assert len(tests) == 1 + len(doc["tests"]["kruskal"]) + len(doc["tests"]["ks"])
    shot(browser, "study")
    only_loopback(browser, live)
