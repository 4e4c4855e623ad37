"""Configuration from the environment (prefix ``PIDPOLE_``) or a ``.env`` file."""

from __future__ import annotations

from functools import lru_cache

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from pidpole_core.tuning.sampling import BLOCK_SIZE


class Settings(BaseSettings):
    """Service settings. Every field is read from ``PIDPOLE_<NAME>``."""

    model_config = SettingsConfigDict(env_prefix="PIDPOLE_", env_file=".env", extra="ignore")

    database_url: str = Field("sqlite:///./pidpole.db", description="SQLAlchemy URL")
    broker_url: str = Field("", description="Celery broker URL; empty runs jobs in-process")
    max_samples: int = Field(100_000_000, ge=1, description="largest samples per job")
    shard_samples: int = Field(
        16 * BLOCK_SIZE, ge=1, description="samples per shard (whole blocks)"
    )
    api_keys: str = Field("", description="comma-separated bearer keys; empty: no auth")
    max_study_plants: int = Field(50, ge=1, description="largest number of plants per study")
    max_identify_rows: int = Field(
        200_000, ge=10, description="largest number of samples POST /v1/identify takes"
    )
    max_active_jobs_per_key: int = Field(
        8, ge=1, description="queued+running jobs per key, and separately studies per key"
    )
    max_active_samples_per_key: int = Field(
        1_000_000_000,
        ge=1,
        description="samples of every queued+running job of a key, studies' jobs included",
    )
    max_body_bytes: int = Field(
        1_000_000, ge=1024, description="largest request body, bytes (413 above)"
    )
    max_identify_bytes: int = Field(
        16_000_000, ge=1024, description="largest body of POST /v1/identify, bytes"
    )
    max_fleet_bytes: int = Field(
        64_000_000, ge=1024, description="largest body of POST /v1/fleets, bytes"
    )
    max_fleet_rows: int = Field(
        2_000_000, ge=10, description="largest number of rows (samples) of one fleet"
    )
    max_fleet_loops: int = Field(10_000, ge=1, description="largest number of loops of a fleet")
    compute_slots: int = Field(
        2, ge=1, description="synchronous computations (evaluate, identify, ...) at once"
    )
    fit_processes: int = Field(
        1,
        ge=0,
        le=64,
        description="processes that parse and fit /v1/identify's logs (0: a worker thread of "
        "the API process, whose other answers then wait while a large log is fitted)",
    )
    compute_wait: float = Field(
        2.0, ge=0, description="seconds a synchronous computation waits for a slot (then 503)"
    )
    body_timeout: float = Field(
        10.0,
        gt=0,
        description="seconds a request body may pause between two chunks before the request "
        "is answered 408 (a slow or stalled upload holds no computation slot meanwhile)",
    )
    body_deadline: float = Field(
        300.0,
        gt=0,
        description="seconds a whole request body may take to arrive (408 after: a trickle of "
        "bytes cannot hold a connection and its buffer for ever)",
    )
    allowed_hosts: str = Field(
        "localhost,127.0.0.1,::1",
        description="comma-separated host names the service answers (the Host header, 400 "
        "otherwise: DNS rebinding cannot reach a keyless local service); '*' answers any",
    )
    embedded_workers: int = Field(2, ge=1, description="threads of the in-process executor")
    embedded_threads: int = Field(
        1,
        ge=1,
        description="threads sampling the blocks of one shard in the in-process executor "
        "(Celery workers use one per process); never changes a result",
    )
    queue_prefix: str = Field("", description="prefix of the Celery queue names")
    visibility_timeout: int = Field(
        3600,
        ge=1,
        description="seconds before Redis redelivers an unacknowledged task (the last resort: "
        "the recovery sweep finds a dead worker's tasks by their missing heartbeat first)",
    )
    task_time_limit: int = Field(3600, ge=1, description="hard time limit of one task, s")
    sweep_interval: float = Field(
        15.0, gt=0, description="seconds between recovery sweeps (lost work is re-dispatched)"
    )
    heartbeat_interval: float = Field(
        10.0, gt=0, description="seconds between the heartbeats of a running step"
    )
    heartbeat_timeout: float = Field(
        60.0,
        gt=0,
        description="seconds without a heartbeat after which a delivered step counts as lost",
    )
    stall_timeout: float = Field(
        1800.0,
        gt=0,
        description="seconds a job or study may keep losing work without progress before it "
        "fails with the reason",
    )
    outage_tolerance: float = Field(
        600.0,
        ge=0,
        description="seconds a worker retries a step through a database or broker outage "
        "before giving it up to the recovery sweep",
    )
    retry_backoff_max: float = Field(
        30.0, gt=0, description="longest wait between two retries of a step, s"
    )

    @property
    def keys(self) -> list[str]:
        return [k.strip() for k in self.api_keys.split(",") if k.strip()]

    @property
    def hosts(self) -> frozenset[str] | None:
        """The allowed host names, lower case, without a port (an entry's port is ignored, as
        the ``Host`` header's is: ``localhost:8000`` allows ``localhost``); ``None`` answers
        any."""
        names = {host_name(h) for h in self.allowed_hosts.split(",")}
        names.discard("")
        return None if "*" in names else frozenset(names)

    @property
    def embedded(self) -> bool:
        return not self.broker_url

    @property
    def sampling_queue(self) -> str:
        return f"{self.queue_prefix}sampling"

    @property
    def reduce_queue(self) -> str:
        return f"{self.queue_prefix}reduce"


def host_name(host: str) -> str:
    """The name of a ``Host`` header (or an allowed-hosts entry) without its port, lower case
    (``[::1]:8000`` is ``::1``).

    >>> host_name("LocalHost:8000"), host_name("[::1]:8000"), host_name("localhost.")
    ('localhost', '::1', 'localhost')
    >>> host_name("[::1]evil.com")   # not a bracketed address with a port: no match
    '[::1]evil.com'
    >>> host_name("::1"), host_name("[::1]")
    ('::1', '::1')
    """
    host = host.strip().lower()
    if host.startswith("["):
        return host[1 : host.find("]")] if host.endswith("]") or "]:" in host else host
    name = host.rsplit(":", 1)[0] if host.count(":") == 1 else host
    return name.rstrip(".")  # "localhost." is localhost (a fully qualified name)


@lru_cache
def get_settings() -> Settings:
    return Settings()
