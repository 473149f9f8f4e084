"""Fan a trainer command's worker tasks out on a Ray cluster, when one is named.

``collect`` (one task per shard) and ``eval-policy`` (one task per capability curve) run their tasks here when
``--ray ADDRESS`` or ``S3D_RAY_ADDRESS`` is given; without either they run as before (local processes, or in
process). ADDRESS is what ``ray.init`` takes: ``auto`` (the cluster this machine belongs to), ``ray://host:10001``
(a remote cluster through Ray Client), or ``local`` (start a private Ray instance on this machine, which is what
the test does). Every Ray worker must have the same packages installed as the driver (the trainer image does); the
tasks are module-level functions, so Ray ships them by reference, and results come back as plain dicts and arrays.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any

#: The environment variable that names the Ray cluster (``--ray`` wins over it).
RAY_ENV = "S3D_RAY_ADDRESS"


def ray_address(cli: str | None = None) -> str | None:
    """The Ray address to use: ``cli`` (``--ray``), else ``$S3D_RAY_ADDRESS``, else None (no Ray)."""
    return cli or os.environ.get(RAY_ENV) or None


def _init(address: str, num_cpus: int | None) -> None:
    import ray

    if ray.is_initialized():
        return
    kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
    if address == "local" and num_cpus:
        kw["num_cpus"] = num_cpus  # only a new local instance can be sized; a cluster has its own resources
    # workers start with the driver's environment: one BLAS/OpenMP thread each (the tasks are MuJoCo rollouts)
    kw["runtime_env"] = {"env_vars": {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}}
    ray.init(address=address, **kw)


def ray_map_unordered(fn: Callable[[Any], Any], items: Iterable[Any], address: str, *, cpus_per_task: float = 1.0,
                      num_cpus: int | None = None, max_in_flight: int = 64) -> Iterator[Any]:
    """``fn(item)`` for every item as Ray tasks on ``address``, yielded as they finish (any order).

    At most ``max_in_flight`` tasks are submitted ahead of the results, so a long item list does not pin its
    arguments in the object store all at once. ``num_cpus`` sizes a ``local`` instance. A task's exception is
    raised here (as Ray's ``RayTaskError``, which is also an instance of the original exception type)."""
    import ray

    _init(address, num_cpus)
    remote = ray.remote(num_cpus=cpus_per_task)(fn)
    it = iter(items)
    pending: list[Any] = []
    for item in it:
        pending.append(remote.remote(item))
        if len(pending) >= max_in_flight:
            break
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        yield ray.get(done[0])
        nxt = next(it, _END)
        if nxt is not _END:
            pending.append(remote.remote(nxt))


def shutdown() -> None:
    """Disconnect from Ray (and stop a ``local`` instance) if this process started it."""
    import ray

    if ray.is_initialized():
        ray.shutdown()


_END = object()
