"""S3D-OWNS planner service."""
