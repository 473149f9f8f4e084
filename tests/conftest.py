"""Suite-wide defaults: planners started by tests (in process or as subprocesses, which inherit the environment)
keep their maps, plans and executions in memory unless a test gives them a data directory of its own."""

import os

os.environ.setdefault("S3D_DATA_DIR", "off")
