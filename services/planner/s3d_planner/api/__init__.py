"""FastAPI shell of the planner: one router per resource over the pure core in ``s3d_planner.core``."""
