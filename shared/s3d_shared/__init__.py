"""S3D-OWNS common code: terrain maps, geometry, Go1 model, schemas."""
