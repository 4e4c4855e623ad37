"""A controller certified over a box of plants: candidates from dominant pole placement, ranked
by their worst case over the box, refined, then proven (docs/method.md §21).

1. **Candidates**: the robust design of the nominal plant (every pole type: its centroids,
   their further modes, and up to ``candidates`` of its kept samples, drawn with the seed);
   only implementable ones (``Kc, Ti, Td > 0``).
2. **Ranking**: each candidate's worst ``|S|`` over the box's 16 corners and centre on a
   log-spaced frequency grid (true delay); for ``"target"`` the candidates within the target
   come first, fastest (nominal load IAE) first.
3. **Refinement** of the best few in log-gains (so they stay implementable), Nelder-Mead on
   that sampled worst case: ``objective="robust"`` minimises it at no loss of integral gain
   (``Ki`` at least ``min_ki``, by default the method's robust controller's, or a quarter of it
   and so on while no certificate is found: the load IAE of a well-damped loop is about
   ``1/Ki``, and without a floor the smallest ``Ms`` is that of no control at all);
   ``"target"`` (with ``max_ms``) minimises the nominal load IAE subject to
   ``max_ms``; both subject to ``max_mks`` on ``|C S|`` when given.
4. **Certificate** of the result by :func:`~pidpole_core.certify.bounds.bound_sensitivity`:
   ``certified`` only when the nominal loop is stable with the true delay (the exact test) and
   the proven bound is finite and, with a target, within it. A target the sampled worst case
   met but the proof did not is tightened and the refinement repeated (up to 4 times). When no
   controller meets the target, the document says so, with the best bound and the largest
   shrink of the region about its centre that admits a certificate for that controller.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize

from .._types import BoolArray, FloatArray
from ..analysis.delay import exact_stable
from ..analysis.measures import evaluate
from ..exceptions import OptionError
from ..implement.forms import standard_form
from ..pieces import Piece, Steps, run_steps
from ..plants.plant import SOPTD
from .bounds import PARAMETERS, Bound, Gains, Region, bound_sensitivity, sensitivity_at

__all__ = ["OBJECTIVES", "PIECES", "Certification", "certify", "certify_steps", "sampled_worst"]

OBJECTIVES = ("robust", "target")
#: frequencies of the sampled worst case, per decade of the plant's time scale
_GRID = 240
#: candidates refined locally
_REFINED = 4


def _grid(region: Region) -> FloatArray:
    tau = max(region.L[1] + 2 * region.zeta[1] * region.T[1], 1e-9)
    return np.geomspace(1e-3 / tau, 1e3 / max(region.L[0], region.T[0] * 1e-2, 1e-9), _GRID)


def _probe_plants(region: Region) -> FloatArray:
    centre = [[0.5 * (lo + hi) for _, (lo, hi) in region.items()]]
    return np.vstack([region.corners(), centre])


def sampled_worst(
    region: Region, gains: FloatArray, tf: float | FloatArray = 0.0, measure: str = "S"
) -> FloatArray:
    """The worst ``|S|`` (or ``|C S|``) of each row of ``gains`` over the region's corners and
    centre on a frequency grid, true delay: a lower estimate of the true worst case, infinite
    when one of those plants is unstable with the true delay (``|S(jw)|`` alone cannot tell;
    the unfiltered loop's test stands in for a filtered one, the proof decides)."""
    from ..analysis.delay import exact_stable_params

    g = np.atleast_2d(np.asarray(gains, dtype=float))
    plants = _probe_plants(region)
    w = _grid(region)
    out = np.empty(g.shape[0])
    tfs = np.broadcast_to(np.asarray(tf, dtype=float), (g.shape[0],))
    K, L, T, Z = (plants[:, i][None, :] for i in range(4))
    each = exact_stable_params(K, L, 1.0 / T, Z, g[:, :1], g[:, 1:2], g[:, 2:3])
    stable: BoolArray = np.all(each, axis=1)
    for i, (row, t) in enumerate(zip(g, tfs, strict=True)):
        if not stable[i]:
            out[i] = math.inf
            continue
        s = sensitivity_at(plants[:, None, :], w[None, :], row, float(t), measure)
        out[i] = float(np.max(s)) if np.all(np.isfinite(s)) else math.inf
    return out


def _filter_tf(gains: Gains, filter_n: float | None, filter_tf: float | None) -> float:
    if filter_tf is not None:
        return float(filter_tf)
    if filter_n is not None:
        kp, _, kd = gains
        return kd / kp / filter_n if kp > 0 and kd > 0 else 0.0
    return 0.0


@dataclass
class Certification:
    """The result of :func:`certify`; ``to_dict()`` is its document."""

    document: dict[str, Any]

    @property
    def certified(self) -> bool:
        return bool(self.document["certified"])

    @property
    def gains(self) -> tuple[float, float, float]:
        g = self.document["gains"]
        return g["Kp"], g["Ki"], g["Kd"]

    def to_dict(self) -> dict[str, Any]:
        return self.document


def certify(
    plant: SOPTD,
    region: Region,
    *,
    max_ms: float | None = None,
    max_mks: float | None = None,
    filter_n: float | None = None,
    filter_tf: float | None = None,
    objective: str | None = None,
    min_ki: float | None = None,
    samples: int = 20_000,
    seed: int = 0,
    preset: str = "published",
    box_scale: str = "plant",
    candidates: int = 400,
    gap: float = 0.01,
) -> Certification:
    """A PID controller for every plant of ``region`` (which contains the nominal ``plant``),
    with a proof (module docstring).

    Parameters
    ----------
    plant : SOPTD
        The nominal plant: the design's candidates are its dominant-pole designs.
    region : Region
        The plants the controller must serve.
    max_ms, max_mks : float, optional
        Targets on ``|S|`` and on ``|C S|`` (noise to the actuator; needs a filter).
    filter_n, filter_tf : float, optional
        A derivative filter ``Kd s/(Tf s + 1)``, ``Tf = Td/N`` or as given.
    objective : {"robust", "target"}, optional
        Minimise the worst-case ``Ms`` (default without ``max_ms``), or the nominal load IAE
        within ``max_ms`` (default with it).
    min_ki : float, optional
        The integral gain ``"robust"`` keeps at least (default: that of the method's robust
        controller, the implementable centroid with the smallest sampled worst case).
    samples, seed, preset, box_scale : the nominal design's sampling.
    candidates : int
        Kept samples per pole type ranked besides the centroids.
    gap : float
        Relative gap of the proven bound to the worst case met.

    Examples
    --------
    >>> from pidpole_core import test_bench
    >>> g = test_bench()["G5"]
    >>> c = certify(g, Region.around(g, 0.1, L=0.2), samples=5000)
    >>> c.certified, c.document["ms_upper_bound"] <= 1.01 * c.document["ms_worst_found"]
    (True, True)
    """
    t0 = time.perf_counter()
    steps = certify_steps(
        plant,
        region,
        max_ms=max_ms,
        max_mks=max_mks,
        filter_n=filter_n,
        filter_tf=filter_tf,
        objective=objective,
        min_ki=min_ki,
        samples=samples,
        seed=seed,
        preset=preset,
        box_scale=box_scale,
        candidates=candidates,
        gap=gap,
    )
    doc = run_steps(steps, PIECES)
    doc["timing"]["total_s"] = time.perf_counter() - t0
    return Certification(doc)


def certify_steps(
    plant: SOPTD,
    region: Region,
    *,
    max_ms: float | None = None,
    max_mks: float | None = None,
    filter_n: float | None = None,
    filter_tf: float | None = None,
    objective: str | None = None,
    min_ki: float | None = None,
    samples: int = 20_000,
    seed: int = 0,
    preset: str = "published",
    box_scale: str = "plant",
    candidates: int = 400,
    gap: float = 0.01,
    chunks: int = 1,
) -> Steps:
    """:func:`certify` as batches of pieces (:mod:`pidpole_core.pieces`; the functions are
    :data:`PIECES`): the nominal design and its candidates; their ranking, in ``chunks``
    pieces; the refinement of the best few, a piece each; each attempt's proof (and the
    ``|C S|`` bound); the rules' bounds, a piece each, with the shrink. Only the tightening of
    the target and the nominal loop's measures (milliseconds) run between batches. The options
    are checked before the first batch; the document is the same for every ``chunks``; its
    ``timing`` has no ``total_s`` (the runner's)."""
    objective = _check(
        plant, region, max_ms, max_mks, filter_n, filter_tf, objective, samples, chunks
    )

    # 1. candidates
    (nominal,) = yield [
        (
            "nominal",
            {
                "plant": plant.to_dict(),
                "samples": samples,
                "seed": seed,
                "preset": preset,
                "box_scale": box_scale,
                "candidates": candidates,
            },
        )
    ]
    g = np.array(nominal["gains"], dtype=float).reshape(-1, 3)
    kept_sources: list[str] = nominal["sources"]
    if g.shape[0] == 0:
        raise OptionError(
            "region", "the nominal design gave no implementable candidate (Kc, Ti, Td > 0)"
        )

    # 2. ranking by the sampled worst case (and for "target", the nominal load IAE of the
    # candidates that meet it), in chunks
    tfs = np.array([_filter_tf(row, filter_n, filter_tf) for row in g])
    search = _Search(region, objective, max_mks, filter_n, filter_tf, 0.0)
    cuts = np.array_split(np.arange(g.shape[0]), min(chunks, g.shape[0]))
    ranked = yield [
        (
            "rank",
            {
                "search": search.to_dict(),
                "gains": g[idx],
                "tfs": tfs[idx],
                "max_ms": max_ms if objective == "target" else None,
            },
        )
        for idx in cuts
    ]
    worst = np.array([w for part in ranked for w in part["worst"]], dtype=float)
    iae_of = [v for part in ranked for v in part["iae"]]
    order = np.argsort(worst)
    # the method's robust controller: the implementable centroid with the smallest worst case
    centroids = [i for i, src in enumerate(kept_sources) if src.endswith("centroid")]
    reference = min(centroids, key=lambda i: worst[i]) if centroids else int(order[0])
    ki_floor = float(g[reference, 1]) if min_ki is None else float(min_ki)
    search = dataclasses.replace(search, ki_floor=ki_floor)
    if objective == "robust":
        # start from the reference and the best-ranked candidates that keep its integral gain
        feasible = [int(i) for i in order if g[i, 1] >= ki_floor and i != reference]
        order = np.array([reference, *feasible, *[int(i) for i in order if g[i, 1] < ki_floor]])
    if objective == "target":
        assert max_ms is not None
        # start from the fastest candidates (load IAE) that meet the sampled target
        meet = [int(i) for i in order if worst[i] <= max_ms]
        fast = sorted(meet, key=lambda i: iae_of[i])
        order = np.array([*fast, *[int(i) for i in order if worst[i] > max_ms]])
    best_candidate = int(order[0])

    # 3. refinement (and 4. the proof, tightening the target when the proof needs it)
    goal = max_ms
    attempts = []
    chosen = None
    for attempt in range(5):
        refined = yield [
            ("refine", {"search": search.to_dict(), "start": g[i], "goal": goal})
            for i in order[:_REFINED]
        ]
        pick = int(np.argmin([r["score"] for r in refined]))
        x = np.array(refined[pick]["x"], dtype=float)
        tf = search.tf(x)
        # the proof is a piece too: a replay between batches stays cheap
        (proof,) = yield [("bound", _proof(region, x, tf, gap, "S", 400_000))]
        bound = Bound(**proof)
        attempts.append(
            {
                "target_used": goal,
                "min_ki": search.ki_floor if objective == "robust" else None,
                "ms_upper_bound": bound.upper,
            }
        )
        chosen = (x, tf, bound)
        if attempt == 4:
            break
        if objective == "robust":
            if math.isfinite(bound.upper) or min_ki is not None:
                break
            # the method's integral gain is too much for the region: a quarter of it, again
            search = dataclasses.replace(search, ki_floor=search.ki_floor / 4.0)
            continue
        if max_ms is None or bound.upper <= max_ms:
            break
        # the sampled worst case missed a peak the proof found: aim lower and refine again
        goal = (goal or max_ms) * min(0.99, max_ms / bound.upper)
    assert chosen is not None
    x, tf, bound = chosen
    kp, ki, kd = (float(v) for v in x)
    ev = evaluate(plant, (kp, ki, kd), Tf=tf)
    exact: dict[str, Any] = ev.exact or {}
    # the exact-delay test of the nominal loop (the filtered loop's when there is a filter)
    stable_nominal = bool(exact_stable(plant, kp, ki, kd)) if tf == 0 else bool(exact["stable"])
    mks = None
    if max_mks is not None:
        (proof,) = yield [("bound", _proof(region, x, tf, gap, "CS", None))]
        mks = Bound(**proof)
    proven = stable_nominal and math.isfinite(bound.upper)
    meets = (max_ms is None or bound.upper <= max_ms) and (
        mks is None or max_mks is None or mks.upper <= max_mks
    )
    certified = bool(proven and meets)
    doc: dict[str, Any] = {
        "certified": certified,
        "gains": {"Kp": kp, "Ki": ki, "Kd": kd},
        "standard": standard_form(kp, ki, kd),
        "filter": {"Tf": tf} if tf > 0 else None,
        "region": region.to_dict(),
        "nominal_plant": plant.to_dict(),
        "objective": objective,
        "min_ki": attempts[-1]["min_ki"],
        "max_ms": max_ms,
        "max_mks": max_mks,
        "ms_upper_bound": bound.upper if math.isfinite(bound.upper) else None,
        "ms_worst_found": bound.worst,
        "worst_plant": bound.worst_plant,
        "worst_frequency": bound.worst_w,
        "mks_upper_bound": None if mks is None else mks.upper,
        "mks_worst_found": None if mks is None else mks.worst,
        "stable_region": bool(proven),
        "nominal": {
            "stable": bool(exact["stable"]),
            "Ms": exact.get("Ms"),
            "Pm": exact.get("Pm"),
            "Gm": exact.get("Gm"),
            "IAE_ld": ev.measures.get("IAE_ld"),
            "IAE_sp": ev.measures.get("IAE_sp"),
        },
        "candidates": {
            "n": int(g.shape[0]),
            "from": "dominant pole placement of the nominal plant: centroids, modes and kept "
            f"samples ({samples} samples, seed {seed}, preset {preset}, box scale {box_scale})",
            "best_ranked": kept_sources[best_candidate],
            "best_ranked_sampled_ms": float(worst[best_candidate]),
            "reference": {
                "source": kept_sources[reference],
                "gains": dict(
                    zip(("Kp", "Ki", "Kd"), (float(v) for v in g[reference]), strict=True)
                ),
                "sampled_ms": float(worst[reference]),
            },
        },
        "method": {
            "gap": bound.gap,
            "gap_target": gap,
            "converged": bound.converged,
            "boxes": bound.boxes,
            "frequency_tails": bound.tails,
            "attempts": attempts,
        },
        "timing": {"design_s": nominal["seconds"], "bound_s": bound.seconds},
    }

    # the classical rules over the same region, a piece each
    from ..tuning.baselines import baseline_gains

    absent: dict[str, str] = {}
    rules = baseline_gains(plant, absent=absent)
    pieces: list[Piece] = [
        (
            "classical",
            {"plant": plant.to_dict(), "region": region.to_dict(), "gains": gains, "gap": gap},
        )
        for gains in rules.values()
    ]
    # with a target not met, the largest shrink of the region that admits a certificate (the
    # shrunk boxes contain the nominal plant: their proof needs its stability too)
    shrink = not certified and max_ms is not None and stable_nominal
    if shrink:
        pieces.append(("shrink", {"region": region.to_dict(), "plant": plant.to_dict(),
                                  "gains": x, "tf": tf, "max_ms": max_ms, "gap": gap}))  # fmt: skip
    rows = yield pieces
    classical: dict[str, Any] = dict(zip(rules, rows[: len(rules)], strict=True))
    classical.update({name: {"gains": None, "reason": why} for name, why in absent.items()})
    doc["classical"] = classical
    if not certified and max_ms is not None:
        doc["largest_certified_shrink"] = float(rows[-1]) if shrink else 0.0
    return doc


def _check(
    plant: SOPTD,
    region: Region,
    max_ms: float | None,
    max_mks: float | None,
    filter_n: float | None,
    filter_tf: float | None,
    objective: str | None,
    samples: int,
    chunks: int,
) -> str:
    """The options' errors (:class:`OptionError` naming the option); the objective."""
    if not region.contains(plant):
        raise OptionError("region", "must contain the nominal plant")
    objective = objective or ("target" if max_ms is not None else "robust")
    if objective not in OBJECTIVES:
        raise OptionError("objective", f"must be one of {', '.join(OBJECTIVES)}")
    if objective == "target" and max_ms is None:
        raise OptionError("objective", "'target' needs max_ms")
    if max_ms is not None and not max_ms > 1:
        raise OptionError("max_ms", "must be > 1")
    if max_mks is not None and not (max_mks > 0 and (filter_n or filter_tf)):
        raise OptionError(
            "max_mks", "must be > 0, with a derivative filter (filter_n or filter_tf)"
        )
    if filter_n is not None and filter_tf is not None:
        raise OptionError("filter_n", "give the filter as filter_n or filter_tf, not both")
    if filter_tf is not None and not (math.isfinite(filter_tf) and filter_tf >= 0):
        raise OptionError("filter_tf", "must be a finite number >= 0")
    if filter_n is not None and not (math.isfinite(filter_n) and filter_n > 0):
        raise OptionError("filter_n", "must be a finite number > 0")
    if samples < 1:
        raise OptionError("samples", "must be >= 1")
    if chunks < 1:
        raise OptionError("chunks", "must be >= 1")
    return objective


# the pieces (module docstring of pidpole_core.pieces): plain arguments in, plain results out


def _nominal_piece(
    plant: dict[str, Any],
    samples: int,
    seed: int,
    preset: str,
    box_scale: str,
    candidates: int,
) -> dict[str, Any]:
    """The nominal plant's robust design; its implementable centroids, modes and kept samples
    (up to ``candidates`` per pole type, drawn with the seed) as candidates."""
    from ..tuning.pipeline import design

    t0 = time.perf_counter()
    nominal = design(SOPTD.from_dict(plant), samples, seed, preset=preset, box_scale=box_scale)
    rng = np.random.default_rng(seed)
    rows, sources = [], []
    for pt, r in nominal.robust.items():
        if r is None:
            continue
        for k, mode in enumerate(r.get("modes") or [r]):
            rows.append((mode["Kp"], mode["Ki"], mode["Kd"]))
            sources.append(f"{pt} centroid" if k == 0 else f"{pt} mode {k + 1}")
        pts = nominal.stable_points(pt)
        pick = rng.choice(len(pts), size=min(candidates, len(pts)), replace=False)
        for p in pts[np.sort(pick)]:
            rows.append((float(p[3]), float(p[4]), float(p[5])))
            sources.append(f"{pt} kept sample")
    g = np.array(rows, dtype=float).reshape(-1, 3)
    ok = (g[:, 0] > 0) & (g[:, 1] > 0) & (g[:, 2] > 0)  # implementable: Kc, Ti, Td > 0
    return {
        "gains": g[ok],
        "sources": [s for s, o in zip(sources, ok, strict=True) if o],
        "seconds": time.perf_counter() - t0,
    }


def _rank_piece(
    search: dict[str, Any], gains: list[list[float]], tfs: list[float], max_ms: float | None
) -> dict[str, Any]:
    """The sampled worst case of each candidate; with ``max_ms``, the nominal load IAE of
    those that meet it (``None`` for the others)."""
    s = _Search.from_dict(search)
    g = np.array(gains, dtype=float).reshape(-1, 3)
    worst = sampled_worst(s.region, g, np.array(tfs, dtype=float))
    iae = [
        s.load_iae(row) if max_ms is not None and w <= max_ms else None
        for row, w in zip(g, worst, strict=True)
    ]
    return {"worst": worst, "iae": iae}


def _refine_piece(search: dict[str, Any], start: list[float], goal: float | None) -> dict[str, Any]:
    """One refinement from ``start`` and its score."""
    s = _Search.from_dict(search)
    x = s.refine(np.array(start, dtype=float), goal)
    return {"x": x, "score": s.score(x, goal)}


def _classical_piece(
    plant: dict[str, Any], region: dict[str, Any], gains: list[float], gap: float
) -> dict[str, Any]:
    """A classical rule's proven worst-case ``Ms`` over the region and its nominal load IAE."""
    p, r, k = SOPTD.from_dict(plant), _region(region), tuple(float(v) for v in gains)
    named = dict(zip(("Kp", "Ki", "Kd"), k, strict=True))
    # a finite bound proves the box stable only with a stable nominal loop (exact test)
    if not exact_stable(p, *k):
        return {
            "gains": named,
            "ms_upper_bound": None,
            "ms_worst_found": None,
            "nominal_IAE_ld": None,
            "reason": "unstable with the true delay on the nominal plant",
        }
    ev = evaluate(p, k)
    b = bound_sensitivity(r, k, gap=gap)
    return {
        "gains": named,
        "ms_upper_bound": b.upper if math.isfinite(b.upper) else None,
        "ms_worst_found": b.worst,
        "nominal_IAE_ld": ev.measures.get("IAE_ld") if ev.stable else None,
    }


def _proof(
    region: Region, gains: FloatArray, tf: float, gap: float, measure: str, max_boxes: int | None
) -> dict[str, Any]:
    """The arguments of a ``bound`` piece."""
    out = {"region": region.to_dict(), "gains": gains, "tf": tf, "gap": gap, "measure": measure}
    return out | ({"max_boxes": max_boxes} if max_boxes is not None else {})


def _bound_piece(region: dict[str, Any], gains: list[float], **options: Any) -> dict[str, Any]:
    """A proof (:func:`~pidpole_core.certify.bounds.bound_sensitivity`): the fields of its
    :class:`~pidpole_core.certify.bounds.Bound`."""
    return dataclasses.asdict(bound_sensitivity(_region(region), np.asarray(gains), **options))


def _shrink_piece(
    region: dict[str, Any],
    plant: dict[str, Any],
    gains: list[float],
    tf: float,
    max_ms: float,
    gap: float,
) -> float:
    """The largest shrink of the region admitting a certificate (:func:`_largest_shrink`)."""
    return _largest_shrink(
        _region(region), SOPTD.from_dict(plant), np.asarray(gains), tf, max_ms, gap
    )


def _region(d: dict[str, Any]) -> Region:
    return Region(**{n: tuple(d[n]) for n in PARAMETERS})


#: the functions of :func:`certify_steps`'s pieces, by name
PIECES: dict[str, Callable[..., Any]] = {
    "nominal": _nominal_piece,
    "rank": _rank_piece,
    "refine": _refine_piece,
    "bound": _bound_piece,
    "classical": _classical_piece,
    "shrink": _shrink_piece,
}


@dataclass(frozen=True)
class _Search:
    """What the refinement scores a controller ``x`` by (module docstring, step 3)."""

    region: Region
    objective: str
    max_mks: float | None
    filter_n: float | None
    filter_tf: float | None
    ki_floor: float

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self) | {"region": self.region.to_dict()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> _Search:
        fields: dict[str, Any] = d | {"region": _region(d["region"])}
        return cls(**fields)

    def tf(self, x: Gains) -> float:
        return _filter_tf(x, self.filter_n, self.filter_tf)

    def terms(self, x: FloatArray, goal: float | None) -> tuple[float, float]:
        """The sampled worst-case ``Ms`` and the penalty of missing ``goal`` and ``max_mks``."""
        tf = self.tf(x)
        ms = float(sampled_worst(self.region, x[None, :], tf)[0])
        penalty = 0.0
        if goal is not None:
            penalty += max(0.0, ms - goal) ** 2
        if self.max_mks is not None:
            mks = float(sampled_worst(self.region, x[None, :], tf, "CS")[0])
            penalty += (max(0.0, mks - self.max_mks) / self.max_mks) ** 2
        return ms, penalty

    def score(self, x: FloatArray, goal: float | None) -> float:
        ms, penalty = self.terms(x, goal)
        if not math.isfinite(ms):
            return math.inf
        if self.objective == "robust":
            return ms + 1e3 * penalty + 1e3 * max(0.0, math.log(self.ki_floor / x[1])) ** 2
        return math.log(self.load_iae(x)) + 1e4 * penalty

    def load_iae(self, x: FloatArray) -> float:
        """The nominal load IAE of the region's centre plant, Padé-3 loop (the measures'
        convention): ``y = K Np Dc / Delta`` for a unit load step at the plant input, realised
        and stepped as :func:`~pidpole_core.analysis.measures.evaluate` does, on 2000 steps
        instead of its 20000 (to where every mode has decayed by ``e^-40``); infinite for an
        unstable loop. (The document's figure is ``evaluate``'s; this is its cheaper twin for
        the search.)"""
        from ..analysis.lti import impulses_on_grid, realise
        from ..analysis.measures import pade_loop

        loop = pade_loop(self.region.centre(), tuple(float(v) for v in x), 3, self.tf(x))
        poles = np.roots(loop.delta)
        if poles.size == 0 or not np.all(np.isfinite(poles)) or np.max(poles.real) >= 0:
            return math.inf
        steps = 2000
        t_end = 40.0 / float(np.min(-poles.real))
        load = realise(loop.K * np.polymul(loop.Np, loop.Dc), loop.delta)  # evaluate's y_ld
        _, ys = impulses_on_grid([load], t_end, steps)
        y, dt = ys[0], t_end / steps
        iae = float(np.sum(np.abs(y[1:]) + np.abs(y[:-1])) * 0.5 * dt)
        return iae if math.isfinite(iae) and iae > 0 else math.inf

    def refine(self, start: FloatArray, goal: float | None) -> FloatArray:
        """Nelder-Mead from ``start`` in log-gains (so the gains stay positive)."""

        def f(z: FloatArray) -> float:
            return self.score(np.exp(z), goal)

        with warnings.catch_warnings(), np.errstate(all="ignore"):
            # an infinite objective (an unstable corner) is an answer here, not a fault
            warnings.simplefilter("ignore", RuntimeWarning)
            res = minimize(
                f,
                np.log(start),
                method="Nelder-Mead",
                options={"xatol": 1e-4, "fatol": 1e-6, "maxiter": 400},
            )
        better = np.isfinite(res.fun) and res.fun <= f(np.log(start))
        x: FloatArray = np.exp(res.x) if better else start
        return x


def _largest_shrink(
    region: Region, plant: SOPTD, x: FloatArray, tf: float, max_ms: float, gap: float
) -> float:
    """The largest factor in (0, 1] by which the region, shrunk about the nominal plant,
    admits a certificate for ``x`` within ``max_ms`` (bisection, 1 % resolution)."""
    lo, hi = 0.0, 1.0
    if bound_sensitivity(region.shrunk(1e-6, plant), x, tf=tf, gap=gap).upper > max_ms:
        return 0.0
    while hi - lo > 0.01:
        mid = 0.5 * (lo + hi)
        b = bound_sensitivity(region.shrunk(mid, plant), x, tf=tf, gap=gap, target=max_ms)
        if b.upper <= max_ms:
            lo = mid
        else:
            hi = mid
    return lo


def region_of(plant: SOPTD, ranges: dict[str, Sequence[float] | None]) -> Region:
    """The region of ``ranges`` (a missing one is the nominal value)."""
    return Region.of(plant, **{n: ranges.get(n) for n in PARAMETERS})
