"""Shared timing helper of the benchmarks: the machine is noisy, so medians."""

from __future__ import annotations

import contextlib
import statistics
import time


def median_time(fn, repeats: int) -> float:
    """Median wall time of ``repeats`` calls of ``fn``, in seconds."""
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def interleaved_times(fns: dict, repeats: int) -> dict[str, list[float]]:
    """Wall times of ``repeats`` rounds, each calling every function of ``fns`` once in turn:
    a ratio of two of them, taken round by round, does not drift with the machine's load."""
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(max(1, repeats)):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return times


def percentile(values, q: float) -> float:
    """The ``q`` quantile of ``values`` (nearest rank)."""
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


@contextlib.contextmanager
def pidpole_server(prefix: str, broker_url: str = "", workers: int = 1, **extra):
    """A real ``pidpole serve`` process (embedded mode unless ``broker_url``, a throwaway
    SQLite file; ``extra`` settings as ``PIDPOLE_*``; ``workers`` server processes) on a free
    loopback port, until /healthz answers; yields its base URL and stops it after."""
    import subprocess
    import tempfile
    from pathlib import Path

    import httpx

    from tests.service.helpers import PIDPOLE, free_port, service_env

    root = Path(__file__).resolve().parents[1]
    port = free_port()
    db = Path(tempfile.mkdtemp(prefix=prefix)) / "bench.db"
    env = service_env(f"sqlite:///{db}", broker_url, **extra)
    subprocess.run([*PIDPOLE, "migrate"], env=env, cwd=root, check=True, capture_output=True)
    server = subprocess.Popen(
        [*PIDPOLE, "serve", "--port", str(port), "--workers", str(workers)],
        env=env,
        cwd=root,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.time() + 60
        while True:
            try:
                httpx.get(f"{base}/healthz", timeout=1)
                break
            except httpx.HTTPError:
                if time.time() > deadline or server.poll() is not None:
                    raise SystemExit("the server did not start") from None
                time.sleep(0.1)
        yield base
    finally:
        server.terminate()
        server.wait(20)
