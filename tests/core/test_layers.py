"""The numerical core stands alone: it imports nothing of the service layers, not even lazily,
and loading it loads no web, queue or database package."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import pidpole_core

CORE = Path(pidpole_core.__file__).parent
LAYERS = {"services", "api", "workers"}
#: web, queue and database packages (and the layers themselves)
FORBIDDEN = LAYERS | {
    "fastapi",
    "starlette",
    "uvicorn",
    "pydantic",
    "pydantic_settings",
    "httpx",
    "celery",
    "kombu",
    "redis",
    "sqlalchemy",
    "alembic",
    "psycopg",
}


def _imported_roots(tree: ast.AST) -> set[str]:
    roots = set()
    for node in ast.walk(tree):  # every import, at module level or inside a function
        if isinstance(node, ast.Import):
            roots |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def test_no_core_module_names_a_service_layer_in_an_import():
    offenders = {}
    for path in sorted(CORE.rglob("*.py")):
        roots = _imported_roots(ast.parse(path.read_text(encoding="utf-8")))
        if roots & FORBIDDEN:
            offenders[str(path.relative_to(CORE))] = sorted(roots & FORBIDDEN)
    assert offenders == {}


def test_the_scan_sees_imports_inside_functions():
    # the check above must catch the lazy kind too (a negative control)
    tree = ast.parse("def f():\n    from services.settings import get_settings\n")
    assert _imported_roots(tree) == {"services"}


def test_importing_every_core_module_loads_no_web_queue_or_database_package():
    script = f"""
import importlib, json, pkgutil, sys
import pidpole_core
names = [m.name for m in pkgutil.walk_packages(pidpole_core.__path__, "pidpole_core.")]
for name in names:
    if not name.endswith("__main__"):
        importlib.import_module(name)
loaded = sorted({{m.split(".")[0] for m in sys.modules}} & set({sorted(FORBIDDEN)!r}))
print(json.dumps({{"modules": len(names), "loaded": loaded}}))
"""
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300, check=True
    )
    report = json.loads(out.stdout)
    assert report["modules"] > 20
    assert report["loaded"] == []


def test_the_command_lines_help_loads_none_of_the_heavy_libraries():
    # issue 14: `pidpole --help` took 0.57 s importing scipy, scikit-learn and python-control
    code = (
        "import sys, contextlib, io\n"
        "from services.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    for argv in (['--help'], ['design', '--help'], ['study', '--help']):\n"
        "        try:\n"
        "            main(argv)\n"
        "        except SystemExit:\n"
        "            pass\n"
        "heavy = ('scipy', 'sklearn', 'control', 'statsmodels', 'matplotlib', 'numba', 'celery',"
        " 'sqlalchemy', 'fastapi')\n"
        "print(sorted(m for m in heavy if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout
