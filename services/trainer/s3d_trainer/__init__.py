"""S3D-OWNS trainer."""
