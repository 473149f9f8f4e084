"""Planner settings, all from environment variables with the ``S3D_`` prefix (e.g. ``S3D_PLANNER_PORT``)."""

from __future__ import annotations

from pydantic_settings import BaseSettings, SettingsConfigDict

from s3d_shared.capability import REPO_ROOT


class PlannerSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="S3D_", extra="ignore")

    planner_host: str = "127.0.0.1"
    planner_port: int = 8080
    #: Largest request body accepted (bytes); larger bodies get 413.
    max_body_bytes: int = 16 * 1024 * 1024
    #: A request body must arrive within this many seconds of the request (else 408 ``request_timeout``).
    body_timeout_s: float = 30.0
    #: A connection's first request head (line and headers) must arrive within this many seconds (else 408 and
    #: the connection closes; ``httpserver.py``).
    header_timeout_s: float = 10.0
    #: Deepest JSON nesting accepted in a body (a map is 3 deep inside a plan request); deeper gets 422.
    max_json_depth: int = 64
    #: Bearer token every route but /health requires (``Authorization: Bearer ...``); unset = no authentication,
    #: the loopback default. compose sets one.
    api_token: str | None = None
    #: Plans computed at once; further requests wait for a slot (each plan is single-threaded numpy/torch).
    max_concurrent_plans: int = 2
    #: Plan requests that may wait for a slot; one more gets 503 ``overloaded`` with ``Retry-After``.
    max_queued_plans: int = 16
    #: Default and largest time budget of one plan (s); past it the request fails with code ``timeout``.
    plan_time_budget_s: float = 30.0
    max_user_maps: int = 128
    #: Total height cells of registered maps kept (oldest evicted first), and of maps sent inline with plans (a
    #: pool of their own, so inline maps never evict registered ones).
    max_user_cells: int = 50_000_000
    max_inline_cells: int = 8_000_000
    #: Per-map planning caches (core/cache.py): the bound of one map's, and of all maps' together (MiB).
    map_cache_mb: int = 256
    max_cache_mb: int = 1024
    max_plans: int = 1000
    #: Execution records kept (oldest evicted).
    max_executions: int = 1000
    #: Where user maps, plans and executions persist (``<data_dir>/planner.sqlite3``, ``persist.py``); ``off`` (or
    #: ``:memory:``) keeps them in memory only. compose mounts a volume here.
    data_dir: str = str(REPO_ROOT / "runs" / "planner")
    #: Retention applied at start-up: rows older than this many days are dropped (0 = no age limit) ...
    data_max_age_days: float = 30.0
    #: ... then the oldest rows until the stored payloads fit in this many bytes.
    data_max_bytes: int = 2 * 1024**3
    torch_threads: int = 1
    #: Zenoh for executions (session from ``S3D_ZENOH_MODE/CONNECT/LISTEN``, see ``s3d_shared.zenoh_io``);
    #: disabled → ``POST .../executions`` answers 503 ``execution_unavailable``.
    zenoh_enabled: bool = True
    #: How long to wait for a robot's liveliness token before refusing an execution (s).
    robot_alive_timeout_s: float = 2.0
