"""S3D-OWNS MuJoCo sim service."""
