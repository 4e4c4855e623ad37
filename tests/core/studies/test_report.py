"""The study report renders in a real browser (headless Chromium) with every figure loaded."""

import html
import json
import re
import shutil
import subprocess

import pytest

from pidpole_core.studies.report import write_report
from pidpole_core.studies.runner import study
from tests.helpers import require

PROBE = """<script>
window.addEventListener("load", () => {
  const imgs = [...document.images];
  const bad = imgs.filter((i) => !(i.complete && i.naturalWidth > 0)).map((i) => i.alt);
  document.body.setAttribute("data-probe", JSON.stringify(
    {total: imgs.length, broken: bad, tables: document.querySelectorAll("table").length}));
});
</script>"""


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    res = study(["G2", "G5"], samples=5000, seed=2, robustness_plants=50)
    out = tmp_path_factory.mktemp("report")
    return res, write_report(res, out)


def test_report_is_self_contained(report):
    res, path = report
    text = path.read_text(encoding="utf-8")
    # nothing outside the file: every image is a data URI, no scripts or stylesheets linked
    sources = re.findall(r'<img[^>]*src="([^"]+)"', text)
    assert sources and all(s.startswith("data:image/png;base64,") for s in sources)
    assert "<link" not in text and "<script" not in text
    # correlation, cost, box plots + five figures per plant
    assert len(sources) == 3 + 5 * 2
    assert json.loads((path.parent / "study.json").read_text()) == res.document


def _probe(page: str, tmp_path) -> dict:
    browser = _chromium()
    require(browser is not None, "chromium is not installed (scripts/setup-browser installs it)")
    assert browser is not None
    probe = tmp_path / "probe.html"
    probe.write_text(page.replace("</body>", PROBE + "</body>"), encoding="utf-8")
    out = subprocess.run(
        [
            browser,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            f"--user-data-dir={tmp_path / 'profile'}",
            "--virtual-time-budget=20000",
            "--dump-dom",
            probe.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    match = re.search(r'data-probe="([^"]*)"', out.stdout)
    assert match, f"the page did not finish loading: {out.stderr[-2000:]}"
    return json.loads(html.unescape(match.group(1)))


def test_every_figure_loads_in_headless_chromium(report, tmp_path):
    _, path = report
    result = _probe(path.read_text(encoding="utf-8"), tmp_path)
    assert result["total"] == 13
    assert result["broken"] == []
    assert result["tables"] >= 5


def test_the_probe_sees_a_broken_figure(report, tmp_path):
    # negative control: a truncated PNG must be reported, or the test above proves nothing
    _, path = report
    text = path.read_text(encoding="utf-8")
    start = text.index("data:image/png;base64,") + len("data:image/png;base64,")
    broken = text[:start] + "iVBORw0KGgoAAAA" + text[text.index('"', start) :]
    result = _probe(broken, tmp_path)
    assert len(result["broken"]) == 1
