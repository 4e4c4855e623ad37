"""Runs: computations written as batches of pieces (:mod:`pidpole_core.pieces`), spread over
the executor like a job's shards. A certification and a fleet are its kinds (:data:`KINDS`).

* :func:`create_run` checks the request by starting the kind's steps (their options are
  checked before the first batch) and stores the run with its first batch's pieces.
* :func:`run_piece` (unit ``piece``) computes one piece and stores its result; the piece that
  completes a batch claims the batch (``runs.advanced``, a conditional update) and dispatches
  the driver.
* :func:`advance` (unit ``advance``, the driver) replays the steps from the start with the
  stored results, which is cheap (every costly part is a piece), and stores the next batch's
  pieces with their dispatch, or the result. A replay that yields a batch other than the
  stored one is a bug, not a fault to retry: the run fails saying so.

Every step is idempotent: pieces' numbers are unique per run, a result is stored only where
none is, the result row's key is the run's; the recovery sweep re-dispatches what is lost
(:func:`due_units`). The document is the library's (:func:`pidpole_core.pieces.run_steps`
computes from the same encoded values), for any number of workers, shards and restarts.
"""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from sqlalchemy import func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from pidpole_core import SOPTD
from pidpole_core.certify import PIECES as CERTIFY_PIECES
from pidpole_core.certify import Region, certify_steps
from pidpole_core.exceptions import OptionError
from pidpole_core.fleet import PIECES as FLEET_PIECES
from pidpole_core.fleet import fleet_document
from pidpole_core.pieces import Piece as PieceSpec
from pidpole_core.pieces import Steps, decode, encode
from pidpole_core.serialize import jsonable

from .db import session_scope
from .errors import InvalidRequest, Transient, run_step
from .models import (
    ACTIVE,
    FINISHED,
    Certification,
    Fleet,
    Piece,
    Run,
    RunResult,
    changed,
    end_run,
    is_active,
    utcnow,
)
from .schemas import CertificationIn
from .units import Unit, add_dispatch_rows, run_task_ids

if TYPE_CHECKING:
    from .dispatch import Dispatcher

log = logging.getLogger(__name__)


def _one(_piece: PieceSpec) -> int:
    return 1


@dataclass(frozen=True)
class RunKind:
    """A kind of run: its model, its steps from the stored ``config``, its pieces' functions,
    and how many of the kind's units (a fleet's loops) a piece holds."""

    model: type[Run]
    steps: Callable[[Mapping[str, Any]], Steps]
    pieces: Mapping[str, Callable[..., Any]]
    units: Callable[[PieceSpec], int] = _one


def certification_steps(config: Mapping[str, Any]) -> Steps:
    """The steps of a certification stored with ``config`` (:func:`certification_config`)."""
    options = dict(config["options"])
    return certify_steps(
        SOPTD.from_dict(config["plant"]),
        Region(**{k: tuple(v) for k, v in config["region"].items()}),
        **options,
    )


def certification_config(cert_in: CertificationIn) -> dict[str, Any]:
    """The stored arguments of a certification's steps (errors name the request's field)."""
    try:
        plant = cert_in.plant.to_plant()
    except OptionError as exc:
        raise InvalidRequest(("body", "plant", exc.option), str(exc)) from None
    except ValueError as exc:
        raise InvalidRequest(("body", "plant"), str(exc)) from None
    try:
        if cert_in.region == "ci95":
            assert cert_in.intervals is not None  # the schema pairs them
            where: tuple[str, ...] = ("body", "intervals", "ci95")
            intervals = cert_in.intervals
            region = Region.from_intervals(intervals.structure, intervals.ci95)
        else:
            where = ("body", "region")
            region = Region.of(plant, **cert_in.region.model_dump())
    except OptionError as exc:
        raise InvalidRequest((*where, exc.option), str(exc)) from None
    except (KeyError, ValueError) as exc:
        raise InvalidRequest(where, f"not usable: {exc}") from None
    if not region.contains(plant):
        raise InvalidRequest(("body", "region"), "the region must contain the nominal plant")
    return {
        "plant": plant.to_dict(),
        "region": region.to_dict(),
        "options": cert_in.options(),
        "budget": cert_in.samples,  # what the key's sample budget counts
    }


def fleet_steps_of(config: Mapping[str, Any]) -> Steps:
    """The steps of a stored fleet: its one batch of pieces is stored with the loops' data
    (the submission's :func:`pidpole_core.fleet.fleet_steps`), so a replay yields the batch's
    names alone (the driver compares names) and makes the document of the results."""
    parts = yield [("tune", {}) for _ in range(int(config["pieces"]))]
    docs = [doc for part in parts for doc in part]
    return fleet_document(docs, config["options"])


def _loops_in(piece: PieceSpec) -> int:
    return len(piece[1].get("loops", ()))


KINDS: dict[str, RunKind] = {
    "certification": RunKind(Certification, certification_steps, CERTIFY_PIECES),
    "fleet": RunKind(Fleet, fleet_steps_of, FLEET_PIECES, _loops_in),
}


class ReplayMismatch(RuntimeError):
    """The steps yielded a batch other than the one stored (a bug: the steps are not a
    function of their arguments and results)."""


def create_run(
    session: Session,
    kind: str,
    request: dict[str, Any],
    config: dict[str, Any],
    owner: str | None,
    first: list[PieceSpec] | None = None,
) -> Run:
    """Insert a queued run of ``kind`` with its first batch's pieces (the caller commits, then
    dispatches them): ``first``, or the first batch of the kind's steps from ``config``. The
    kind's option errors are :class:`InvalidRequest` naming the field."""
    spec = KINDS[kind]
    batch = first
    if batch is None:
        try:
            batch = next(spec.steps(config))
        except OptionError as exc:
            raise InvalidRequest(("body", exc.option), str(exc)) from None
        except StopIteration:  # no pieces at all: the driver stores the result at once
            batch = []
    run = spec.model(owner=owner, status="queued", request=request, config=config)
    run.batches, run.advanced = 1, -1
    run.pieces = _rows(batch, 0, 0, units=spec.units)
    run.pieces_total, run.pieces_done = len(batch), 0
    run.units_total, run.units_done = sum(p.units for p in run.pieces), 0
    session.add(run)
    session.flush()
    return run


def _rows(
    batch: list[PieceSpec],
    batch_no: int,
    first: int,
    run_id: str | None = None,
    units: Callable[[PieceSpec], int] = _one,
) -> list[Piece]:
    return [
        Piece(
            run_id=run_id,
            number=first + i,
            batch=batch_no,
            name=piece[0],
            args=encode(piece[1]),
            attempts=0,
            units=units(piece),
        )
        for i, piece in enumerate(batch)
    ]


def first_units(run: Run) -> list[Unit]:
    """The units a new run starts with: its pieces, or the driver when it has none."""
    if not run.pieces:
        return [Unit("advance", run.id)]
    return [Unit("piece", run.id, p.number) for p in run.pieces]


def start_run(s: Session, run_id: str) -> None:
    s.execute(
        update(Run)
        .where(Run.id == run_id, Run.status == "queued")
        .values(status="running", started_at=utcnow())
    )


def run_piece(url: str, run_id: str, number: int) -> bool:
    """Compute piece ``number`` of the run unless it is stored or the run has ended.

    Returns True when the caller should dispatch the driver: this piece completed its batch
    and claimed it, or it was stored already, its batch is complete and nothing follows it
    yet (an earlier delivery may have died before dispatching; a duplicate driver is harmless).
    """
    with session_scope(url) as s:
        run = s.get(Run, run_id)
        if run is None or run.status in FINISHED:
            return False
        piece = s.execute(
            select(Piece).where(Piece.run_id == run_id, Piece.number == number)
        ).scalar_one_or_none()
        if piece is None:
            return False
        batch, already = piece.batch, piece.result is not None
        if not already:
            start_run(s, run_id)
            piece.attempts += 1
            fn = KINDS[run.kind].pieces[piece.name]
            args = decode(piece.args)
    if not already:
        t0 = time.perf_counter()
        result = encode(fn(**args))
        with session_scope(url) as s:
            # conditional: a concurrent duplicate of this piece cannot store twice
            s.execute(
                update(Piece)
                .where(Piece.run_id == run_id, Piece.number == number, Piece.result.is_(None))
                .values(result=result, seconds=time.perf_counter() - t0)
            )
    with session_scope(url) as s:
        done, units = s.execute(
            select(func.count(), func.coalesce(func.sum(Piece.units), 0))
            .select_from(Piece)
            .where(Piece.run_id == run_id, Piece.result.is_not(None))
        ).one()
        # never backwards: a concurrent piece may have counted more already
        s.execute(
            update(Run)
            .where(Run.id == run_id, Run.pieces_done <= done)
            .values(pieces_done=done, units_done=units, stalled_since=None)
        )
        missing = s.execute(
            select(func.count())
            .select_from(Piece)
            .where(Piece.run_id == run_id, Piece.batch == batch, Piece.result.is_(None))
        ).scalar_one()
        if missing:
            return False
        claim = (
            update(Run)
            .where(Run.id == run_id, is_active(Run.status), Run.advanced < batch)
            .values(advanced=batch)
        )
        if changed(s, claim) == 1:
            return True
        run = s.get(Run, run_id)
        return (
            already
            and run is not None
            and run.status in ACTIVE
            and run.batches == batch + 1
            and s.get(RunResult, run_id) is None
        )


def advance(url: str, run_id: str, dispatcher: Dispatcher) -> bool:
    """Replay the run's steps with the stored results; store and dispatch the next batch, or
    store the result (module docstring). True when the run has its result."""
    with session_scope(url) as s:
        run = s.get(Run, run_id)
        if run is None or run.result is not None:
            return run is not None
        if run.status in FINISHED:
            return False
        kind, config, started = run.kind, run.config, run.started_at or run.created_at
        stored = s.execute(
            select(Piece.batch, Piece.name, Piece.result)
            .where(Piece.run_id == run_id)
            .order_by(Piece.number)
        ).all()
    by_batch: dict[int, list[tuple[str, str | None]]] = {}
    for b, name, result in stored:
        by_batch.setdefault(b, []).append((name, result))
    steps = KINDS[kind].steps(config)
    b, number = 0, 0
    try:
        batch = next(steps)
        while True:
            if not batch:  # nothing to run: no rows, on to the next
                batch = steps.send([])
                continue
            have = by_batch.get(b)
            if have is None:
                _store_batch(url, dispatcher, run_id, batch, b, number)
                return False
            if [name for name, _ in have] != [name for name, _ in batch]:
                raise ReplayMismatch(
                    f"batch {b}: the steps yielded {len(batch)} pieces, {len(have)} are stored"
                )
            if any(kw for _, kw in batch) and _stored_args(url, run_id, b) != [
                encode(kw) for _, kw in batch
            ]:
                # the steps computed other arguments from the same results (a platform's
                # rounding): the stored results are not theirs
                raise ReplayMismatch(f"batch {b}: the pieces' arguments differ from the stored")
            if any(result is None for _, result in have):
                return False  # pieces still running (the sweep re-dispatches lost ones)
            results = [decode(result) for _, result in have if result is not None]
            b, number = b + 1, number + len(batch)
            batch = steps.send(results)
    except StopIteration as stop:
        doc = stop.value
    doc = jsonable(doc)
    doc.setdefault("timing", {})["total_s"] = (utcnow() - started).total_seconds()
    try:
        with session_scope(url) as s:
            if not end_run(s, Run, run_id, "succeeded"):  # cancelled or failed meanwhile
                return False
            s.add(RunResult(run_id=run_id, document=doc))
    except IntegrityError:  # a duplicate driver got there first
        log.info("run %s: result already stored", run_id)
    return True


def _stored_args(url: str, run_id: str, batch: int) -> list[str]:
    with session_scope(url) as s:
        return list(
            s.execute(
                select(Piece.args)
                .where(Piece.run_id == run_id, Piece.batch == batch)
                .order_by(Piece.number)
            ).scalars()
        )


def _store_batch(
    url: str, dispatcher: Dispatcher, run_id: str, batch: list[PieceSpec], b: int, first: int
) -> None:
    """Store batch ``b``'s pieces and their dispatch in one transaction, then send them."""
    with session_scope(url) as s:
        kind = s.execute(select(Run.kind).where(Run.id == run_id)).scalar_one()
    rows = _rows(batch, b, first, run_id, KINDS[kind].units)
    ids = dispatcher.prepare([Unit("piece", run_id, p.number) for p in rows])
    try:
        with session_scope(url) as s:
            s.add_all(rows)
            s.execute(
                update(Run)
                .where(Run.id == run_id)
                .values(
                    batches=b + 1,
                    pieces_total=Run.pieces_total + len(rows),
                    units_total=Run.units_total + sum(p.units for p in rows),
                    stalled_since=None,
                )
            )
            add_dispatch_rows(s, ids)
    except IntegrityError:  # a duplicate driver stored this batch first: it dispatches
        dispatcher.forget(ids)
        return
    except Exception:
        dispatcher.forget(ids)
        raise
    dispatcher.send(ids)


def due_units(s: Session, runs: list[Run]) -> list[tuple[Unit, Any]]:
    """The units the active ``runs`` still need, with when the need arose: pieces without a
    result; with none, the driver (while there is no result)."""
    out: list[tuple[Unit, Any]] = []
    for run in runs:
        missing = (
            s.execute(select(Piece.number).where(Piece.run_id == run.id, Piece.result.is_(None)))
            .scalars()
            .all()
        )
        if missing:
            out += [(Unit("piece", run.id, int(n)), run.created_at) for n in missing]
        elif s.get(RunResult, run.id) is None:
            out.append((Unit("advance", run.id), run.created_at))
    return out


def fail_run(url: str, run_id: str, message: str) -> None:
    with session_scope(url) as s:
        end_run(s, Run, run_id, "failed", message)


def cancel_run(s: Session, run: Run) -> list[tuple[str, list[str]]]:
    """Cancel the run; ``(run id, task ids to revoke)``."""
    ended = end_run(s, Run, run.id, "cancelled")
    s.refresh(run)
    return [(run.id, run_task_ids(s, run.id))] if ended else []


def run_unit(unit: Unit, dispatcher: Dispatcher, transient: Transient) -> None:
    """Run a run's unit (the caller holds its heartbeat); a piece that completed its batch
    dispatches the driver."""
    url, run_id = dispatcher.url, unit.owner_id
    fail = functools.partial(fail_run, url, run_id)
    if unit.kind == "piece":
        assert unit.index is not None
        step: Callable[[], bool] = functools.partial(run_piece, url, run_id, unit.index)
    else:
        step = functools.partial(advance, url, run_id, dispatcher)
    due = run_step(step, unit.describe(), f"run {run_id}", fail, transient)
    if unit.kind == "piece" and due:
        dispatcher.submit([Unit("advance", run_id)])
