# syntax=docker/dockerfile:1
# S3D-OWNS planner service (FastAPI + uvicorn on :8080). Build from the repo root:
#   docker build -f docker/planner.Dockerfile -t s3d-planner .
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    S3D_MODELS_DIR=/app/models \
    S3D_PLANNER_HOST=0.0.0.0 \
    S3D_PLANNER_PORT=8080

WORKDIR /app

# torch first, from the CPU wheel index (the PyPI default would pull a CUDA build); requirements.lock pins the
# same version, so the next step keeps it.
RUN pip install --index-url https://download.pytorch.org/whl/cpu torch==2.13.0

COPY requirements.lock /app/requirements.lock
RUN pip install -r /app/requirements.lock

# Editable installs keep the sources at /app, so s3d_shared's REPO_ROOT is /app (models/, runs/ below it).
COPY shared/ /app/shared/
COPY services/planner/ /app/services/planner/
RUN pip install -e /app/shared -e /app/services/planner

# Default cost models / capability (compose mounts the `models` volume over this, seeded from it).
COPY models/ /app/models/

RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin s3d \
    && mkdir -p /app/runs /app/out \
    && chown -R s3d:s3d /app/models /app/runs /app/out
USER s3d

EXPOSE 8080
# slim has no curl: probe /health with the standard library.
HEALTHCHECK --interval=15s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import os, sys, urllib.request; port = os.environ.get('S3D_PLANNER_PORT', '8080'); sys.exit(0 if urllib.request.urlopen(f'http://127.0.0.1:{port}/health', timeout=4).status == 200 else 1)"]

CMD ["python", "-m", "s3d_planner", "serve"]
