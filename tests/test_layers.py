"""The layers: the numerical core imports nothing of the service, not even lazily, and loading
it loads no web, queue or database package; services never import the API or the workers, the
workers never the API; the service is imported only by its installed names (``pidpole.*``);
no module of the core shares its name with a function."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import pidpole_core

CORE = Path(pidpole_core.__file__).parent
ROOT = CORE.parent
#: the service's installed namespace, and the folders' names it must never be imported by
LAYERS = {"pidpole", "services", "api", "workers"}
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
    tree = ast.parse("def f():\n    from pidpole.services.settings import get_settings\n")
    assert _imported_roots(tree) == {"pidpole"}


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
        "from pidpole_core.cli import main\n"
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


def _imported_modules(path: Path, package: str) -> set[str]:
    """Every module an import in ``path`` names, absolute (relative ones resolved against
    ``package``, the dotted package the file is in)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                base = node.module or ""
            else:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([node.module] if node.module else []))
            out.add(base)
            out |= {f"{base}.{alias.name}" for alias in node.names}
    return out


def _layer_imports(folder: str) -> dict[str, set[str]]:
    found = {}
    for path in sorted((ROOT / folder).rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = ["pidpole", *rel.parts]  # services/db -> pidpole.services.db
        found[str(rel)] = _imported_modules(path, ".".join(parts[:-1]))
    return found


def _offenders(folder: str, forbidden: tuple[str, ...]) -> dict[str, list[str]]:
    out = {}
    for name, modules in _layer_imports(folder).items():
        bad = sorted(
            m for m in modules if m.startswith(forbidden) or m in {f.rstrip(".") for f in forbidden}
        )
        if bad:
            out[name] = bad
    return out


def test_services_import_neither_the_api_nor_the_workers():
    assert _offenders("services", ("pidpole.api.", "pidpole.workers.")) == {}


def test_workers_never_import_the_api():
    assert _offenders("workers", ("pidpole.api.",)) == {}


def test_the_layer_scan_resolves_relative_imports():
    # a negative control: ``from ..api import x`` in services/ is pidpole.api.x
    path = ROOT / "tests" / "_probe_relative.py"
    path.write_text("from ..api.main import create_app\n", encoding="utf-8")
    try:
        assert "pidpole.api.main" in _imported_modules(path, "pidpole.services")
    finally:
        path.unlink()


def test_the_service_is_imported_by_its_installed_names_only():
    # ``import services`` would load the same files a second time under another name
    offenders = {}
    for folder in ("pidpole_core", "services", "api", "workers", "tests", "benchmarks"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            roots = _imported_roots(ast.parse(path.read_text(encoding="utf-8")))
            if roots & {"services", "api", "workers"}:
                offenders[str(path.relative_to(ROOT))] = sorted(
                    roots & {"services", "api", "workers"}
                )
    assert offenders == {}


def test_no_module_of_the_core_shares_its_name_with_a_function():
    # after ``import pidpole_core.tuning.matching`` the package's attribute ``matching`` is the
    # module, and no public name of a package is also one of its modules
    import importlib
    import pkgutil

    clashes = []
    for info in pkgutil.walk_packages(pidpole_core.__path__, "pidpole_core."):
        if info.name.endswith("__main__"):
            continue
        module = importlib.import_module(info.name)
        parent_name, _, leaf = info.name.rpartition(".")
        parent = sys.modules[parent_name]
        exported = set(getattr(parent, "__all__", ()))
        if getattr(parent, leaf) is not module or leaf in exported:
            clashes.append(info.name)
    assert clashes == []


def test_old_module_paths_import_the_moved_module_with_a_deprecation_warning():
    import importlib
    import warnings

    from pidpole_core._moved import MOVED

    for old, new in sorted(MOVED.items()):
        sys.modules.pop(f"pidpole_core.{old}", None)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            module = importlib.import_module(f"pidpole_core.{old}")
        assert module is importlib.import_module(f"pidpole_core.{new}"), old
        assert any(issubclass(w.category, DeprecationWarning) for w in caught), old
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        kernel = importlib.import_module("pidpole_core.pipeline.kernel")  # below an old package
    from pidpole_core.tuning.pipeline.kernel import sample_shard

    assert kernel.sample_shard is sample_shard
