"""Suite-wide defaults: planners started by tests (in process or as subprocesses, which inherit the environment)
keep their maps, plans and executions in memory unless a test gives them a data directory of its own; and one
OpenBLAS thread, as the services and CLIs set before numpy loads (the cost head's small matmuls run 30-40x slower
with a thread pool on this machine: docs/architecture.md, the fast cost head)."""

import os

os.environ.setdefault("S3D_DATA_DIR", "off")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
