"""``pidpole fleet``: every loop of a plant identified and tuned in one run."""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any

from ..choices import BOX_SCALES, LOG_DELIMITERS, LOG_TIME_UNITS, PRESET_NAMES, STRUCTURES
from ..exceptions import DataError
from ._args import UsageError, count
from ._output import fmt, print_json, progress_bar


def add_commands(sub: Any) -> None:
    f = sub.add_parser(
        "fleet",
        help="identify and tune every loop of a plant (a long CSV or a folder of logs)",
        description="Identify a model of every loop from its logged step test, design its "
        "robust controller (SIMC beside it), or say why the loop cannot be tuned; then rank "
        "the loops by what to act on first (docs/method.md §22). The input is one long CSV "
        "with a loop-id column (rows in any order of loops, read line by line) or a folder of "
        "per-loop logs (--dir), each read as 'pidpole identify' reads a log.",
    )
    f.add_argument("files", nargs="*", metavar="FILE.csv", help="long-format logs (--loop COL)")
    f.add_argument("--dir", metavar="DIR", help="a folder of per-loop logs (file name = loop)")
    g = f.add_argument_group("the columns (a header's name or a 1-based number)")
    g.add_argument("--loop", metavar="COL", help="the loop-id column of a long CSV")
    g.add_argument("--time", default="t", metavar="COL", help="time column (t)")
    g.add_argument("--input", default="u", metavar="COL", help="input column (u)")
    g.add_argument("--output", default="y", metavar="COL", help="output column (y)")
    g.add_argument("--delimiter", choices=LOG_DELIMITERS, help="between cells (detected)")
    g.add_argument("--decimal", choices=(".", ","), help="the decimal mark (detected)")
    g.add_argument("--time-unit", choices=LOG_TIME_UNITS, default="s", help="(s)")
    g.add_argument(
        "--current",
        metavar="FILE.csv",
        help="the loops' current controllers: a CSV with the loop column and Kp, Ki, Kd",
    )
    d = f.add_argument_group("the design of each loop")
    d.add_argument("--samples", type=count, default=20_000, help="Monte Carlo samples (20000)")
    d.add_argument("--seed", type=count, default=0, help="random seed (0)")
    d.add_argument("--preset", choices=PRESET_NAMES, default="published", help="(published)")
    d.add_argument("--box-scale", choices=BOX_SCALES, default="plant", help="(plant)")
    d.add_argument("--max-ms", type=float, metavar="MS", help="robustness target (2)")
    d.add_argument("--structure", choices=STRUCTURES, default="auto", help="the models' (auto)")
    d.add_argument(
        "--max-nrmse", type=float, default=30.0, help="above this NRMSE (%%) a loop is not tuned"
    )
    d.add_argument(
        "--certify", action="store_true", help="certify each controller over its 95 %% intervals"
    )
    r = f.add_argument_group("running and output")
    r.add_argument("--shards", type=count, default=1, help="processes tuning loops at once (1)")
    r.add_argument("--batch", type=count, default=20, help="loops per piece of work (20)")
    r.add_argument("--csv", metavar="OUT.csv", help="write one row per loop")
    r.add_argument("--json", action="store_true", help="print the fleet's JSON document")
    r.add_argument("--no-progress", action="store_true", help="never show progress")
    f.set_defaults(func=cmd_fleet)


def _sources(args: argparse.Namespace) -> tuple[list[Any], int]:
    """The loops' readers, and how many loops they hold."""
    from ..fleet import read_folder, read_long

    columns = {
        "time": args.time,
        "input": args.input,
        "output": args.output,
        "delimiter": args.delimiter,
        "decimal": args.decimal,
        "time_unit": args.time_unit,
    }
    if args.dir is not None and args.files:
        raise UsageError("give the long CSV files or --dir, not both")
    if args.dir is not None:
        loops = list(read_folder(args.dir, **columns))
        return [loops], len(loops)
    if not args.files:
        raise UsageError("give the loops: FILE.csv ... with --loop COL, or --dir DIR")
    if args.loop is None:
        raise UsageError("a long CSV needs --loop COL, the column of the loop ids")
    readers = []
    for path in args.files:
        try:
            readers.append(read_long(path, loop=args.loop, **columns))
        except OSError as exc:
            raise UsageError(f"{path}: {exc.strerror or exc}") from None
        except (ValueError, DataError) as exc:
            raise UsageError.of(exc, f"{path}: ") from None
    names = [n for r in readers for n in r.names]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise UsageError(f"loop ids in more than one file: {', '.join(repeated[:5])}")
    return readers, len(names)


def _batches(loops: Iterable[Any], size: int) -> Iterator[list[Any]]:
    it = iter(loops)
    while batch := list(itertools.islice(it, size)):
        yield batch


def _tune(kw: str, single: bool = False) -> str:
    """A piece through the codec (the service's arguments and results, exactly); ``single``:
    one BLAS thread (beside other processes on the same cores, as the workers run)."""
    from ..fleet.tune import tune_batch
    from ..pieces import decode, encode

    if not single:
        return encode(tune_batch(**decode(kw)))
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        return encode(tune_batch(**decode(kw)))


def cmd_fleet(args: argparse.Namespace) -> int:
    from ..fleet import fleet_document, read_current
    from ..fleet.tune import _options, write_csv
    from ..pieces import decode, encode
    from ..serialize import jsonable

    t0 = time.perf_counter()
    options = {
        "samples": args.samples,
        "seed": args.seed,
        "preset": args.preset,
        "box_scale": args.box_scale,
        "max_ms": args.max_ms,
        "structure": args.structure,
        "max_nrmse": args.max_nrmse,
        "certify": args.certify,
    }
    try:
        opts = _options(options)
    except ValueError as exc:
        raise UsageError.of(exc) from None
    current = None
    if args.current is not None:
        try:
            current = read_current(args.current, args.loop or "loop")
        except OSError as exc:
            raise UsageError(f"--current {args.current}: {exc.strerror or exc}") from None
        except (ValueError, DataError) as exc:
            raise UsageError(f"--current {args.current}: {exc}") from None
    readers, total = _sources(args)
    loops = itertools.chain.from_iterable(readers)
    bar = progress_bar(args, "tuning loops", "loop")
    if bar is not None:
        bar.total = total
    print(f"pidpole: {total} loops to tune", file=sys.stderr)
    docs: list[dict[str, Any]] = []
    cur = {k: list(v) for k, v in (current or {}).items()}

    def piece(batch: list[Any]) -> str:
        names = {d.loop for d in batch}
        mine = {k: v for k, v in cur.items() if k in names} or None
        return encode({"loops": [d.to_dict() for d in batch], "options": opts, "current": mine})

    def collect(result: str) -> None:
        part = decode(result)
        docs.extend(part)
        if bar is not None:
            bar.update(len(part))

    if args.shards == 1:
        for batch in _batches(loops, args.batch):
            collect(_tune(piece(batch)))
    else:
        # batches in flight at most twice the processes: the loops stream through
        with ProcessPoolExecutor(args.shards) as pool:
            pending: list[Future[str]] = []
            for batch in _batches(loops, args.batch):
                pending.append(pool.submit(_tune, piece(batch), True))
                while len(pending) >= 2 * args.shards:
                    collect(pending.pop(0).result())
            for future in pending:
                collect(future.result())
    if bar is not None:
        bar.close()
    doc = fleet_document(docs, opts)
    doc["timing"] = {"total_s": time.perf_counter() - t0, "loops_per_s": total / max(
        time.perf_counter() - t0, 1e-9)}  # fmt: skip
    if args.csv:
        with open(args.csv, "w", newline="", encoding="utf-8") as fh:
            write_csv(jsonable(doc), fh)  # as JSON has it (an infinite Ms is empty): the service's
    if args.json:
        print_json(doc)
    else:
        print(format_fleet(doc))
    return 0


def format_fleet(doc: dict[str, Any], top: int = 20) -> str:
    s = doc["summary"]
    not_tuned = ", ".join(f"{k} {v}" for k, v in s["not_tuned"].items()) or "none"
    lines = [
        f"{s['loops']} loops: {s['tuned']} tuned, {s['loops'] - s['tuned']} not tuned "
        f"({not_tuned}); {s['with_current']} with a current controller",
        "",
        f"act on first (of {len(s['ranking'])} ranked):",
    ]
    for k, r in enumerate(s["ranking"][:top], start=1):
        lines.append(f"  {k:>3}. {r['loop']:<16} {r['why']}")
    if len(s["ranking"]) > top:
        lines.append(f"  ... and {len(s['ranking']) - top} more (--csv or --json for all)")
    lines += ["", f"{'loop':<16} {'model':<12} {'dc gain':>10} {'L':>9} {'Kc':>10} "
              f"{'Ti':>9} {'Td':>9} {'Ms':>6}  controller"]  # fmt: skip
    for d in doc["loops"][: 3 * top]:
        m, c = d["model"] or {}, d["controller"]
        if c is None:
            lines.append(f"{d['loop']:<16} {'-':<12} {'':>10} {'':>9}   not tuned: {d['reason']}")
            continue
        st = c["standard"] or {}
        rec = (d["recommended"] or {}).get("controller")
        lines.append(
            f"{d['loop']:<16} {m['structure']:<12} {fmt(m['dc_gain']):>10} "
            f"{fmt(m['plant']['L']):>9} {fmt(st.get('Kc')):>10} {fmt(st.get('Ti')):>9} "
            f"{fmt(st.get('Td')):>9} {fmt(c['measures']['Ms'])[:6]:>6}  {c['source']}"
            + (f" (recommended: {rec})" if rec and rec != c["source"] else "")
        )
    if len(doc["loops"]) > 3 * top:
        lines.append(f"... {len(doc['loops']) - 3 * top} more loops (--csv or --json)")
    lines.append(f"time    {doc['timing']['total_s']:.1f} s")
    return "\n".join(lines)
