"""The README's Python examples run as written, in order, in a fresh directory."""

import re
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def python_blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def test_the_readme_has_python_examples():
    assert len(python_blocks(README.read_text(encoding="utf-8"))) >= 3


def test_the_block_finder_sees_every_block():
    # a negative control for the extraction: two blocks, the second after other text
    text = "a\n```python\nx = 1\n```\nb\n```sh\nls\n```\n```python\nprint(x)\n```\n"
    assert python_blocks(text) == ["x = 1\n", "print(x)\n"]


def test_readme_python_examples_run_in_order(tmp_path):
    script = "\n".join(python_blocks(README.read_text(encoding="utf-8")))
    out = subprocess.run(
        [sys.executable, "-c", script],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "True" in out.stdout  # the examples print the loops' stability


ROOT = README.parent
#: a path in the repository, as docstrings, help texts and the README cite them (not after
#: a "/": ``/docs/oauth2-redirect`` is a URL's path)
CITED = re.compile(
    r"(?<![\w/])((?:docs|pidpole_core|services|api|workers|tests|benchmarks|scripts)/[\w./-]*\w)"
)


def cited_paths(text: str) -> set[str]:
    return set(CITED.findall(text))


def test_the_citation_finder_sees_paths():
    text = 'see docs/method.md §6 and ``pidpole_core/tuning/pipeline/`` or "scripts/test".'
    assert cited_paths(text) == {"docs/method.md", "pidpole_core/tuning/pipeline", "scripts/test"}
    assert cited_paths("GET /docs/oauth2-redirect, http://host/api/x") == set()


def test_every_cited_file_exists():
    sources = [README, *ROOT.glob("pidpole_core/**/*.py"), *ROOT.glob("services/**/*.py")]
    sources += [*ROOT.glob("api/**/*.py"), *ROOT.glob("workers/**/*.py"), ROOT / "docs/method.md"]
    missing: dict[str, list[str]] = {}
    for path in sources:
        for cited in cited_paths(path.read_text(encoding="utf-8")):
            if not (ROOT / cited).exists():
                missing.setdefault(cited, []).append(str(path.relative_to(ROOT)))
    assert missing == {}
