"""Module paths of releases before the core was arranged by concern, still importable.

``import pidpole_core.gains`` (say) warns with a :class:`DeprecationWarning` and gives the
module at its new path, the same object (so ``monkeypatch`` on either name patches both).
Only the old *module paths* are kept: the public names of ``pidpole_core`` never moved.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings
from types import ModuleType

#: old module (below ``pidpole_core.``) -> its module now
MOVED = {
    "baselines": "tuning.baselines",
    "batch": "analysis.batch",
    "centroid": "tuning.centroid",
    "compare": "studies.comparison",
    "delay": "analysis.delay",
    "forms": "implement.forms",
    "gains": "tuning.matching",
    "identify": "plants.identification",
    "kmeans": "tuning.clustering",
    "loop": "analysis.loop",
    "lti": "analysis.lti",
    "measures": "analysis.measures",
    "pade": "analysis.pade",
    "pipeline": "tuning.pipeline",
    "plant": "plants.plant",
    "reduce": "plants.halfrule",
    "report": "studies.report",
    "responses": "analysis.timeresp",
    "robustness": "analysis.robustness",
    "rules": "studies.rules",
    "sampling": "tuning.sampling",
    "stability": "analysis.stability",
    "stats": "studies.stats",
    "study": "studies.runner",
    "targets": "tuning.targets",
}


def new_name(old: str) -> str | None:
    """The module path now of an old one (``pidpole_core.pipeline.kernel`` ->
    ``pidpole_core.tuning.pipeline.kernel``), ``None`` when ``old`` never moved."""
    parts = old.split(".")
    if len(parts) < 2 or parts[0] != "pidpole_core" or parts[1] not in MOVED:
        return None
    return ".".join(["pidpole_core", MOVED[parts[1]], *parts[2:]])


class _Alias(importlib.abc.Loader):
    def __init__(self, target: str) -> None:
        self.target = target

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        warnings.warn(
            f"{spec.name} is now {self.target}; the old module path will be removed",
            DeprecationWarning,
            stacklevel=2,
        )
        return importlib.import_module(self.target)

    def exec_module(self, module: ModuleType) -> None:
        pass  # the target module ran when it was imported


class MovedFinder(importlib.abc.MetaPathFinder):
    """Finds the old module paths (:data:`MOVED`) and loads the module at its new path."""

    def find_spec(
        self, fullname: str, path: object = None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        moved = new_name(fullname)
        if moved is None:
            return None
        return importlib.machinery.ModuleSpec(fullname, _Alias(moved))


def install() -> None:
    """Put the finder on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, MovedFinder) for f in sys.meta_path):
        # first: the path finder would load a submodule of an old package path a second time
        sys.meta_path.insert(0, MovedFinder())
