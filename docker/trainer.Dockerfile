# syntax=docker/dockerfile:1
# S3D-OWNS trainer (policy stages, cost datasets, fits, predictors). Build from the repo root:
#   docker build -f docker/trainer.Dockerfile -t s3d-trainer .
# Writes models/ (the compose `models` volume) and runs/ (logs and checkpoints).
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MUJOCO_GL=egl \
    S3D_MODELS_DIR=/app/models

WORKDIR /app

# torch first, from the CPU wheel index; requirements.lock pins the same version.
RUN pip install --index-url https://download.pytorch.org/whl/cpu torch==2.13.0

COPY requirements.lock /app/requirements.lock
RUN pip install -r /app/requirements.lock

COPY shared/ /app/shared/
COPY services/trainer/ /app/services/trainer/
RUN pip install -e /app/shared -e /app/services/trainer

COPY models/ /app/models/

RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin s3d \
    && mkdir -p /app/runs /app/out \
    && chown -R s3d:s3d /app/models /app/runs /app/out
USER s3d

# A batch job, not a server: no HEALTHCHECK. Pick the job with the command, e.g.
#   docker compose run --rm trainer python -m s3d_trainer eval-policy --quick
CMD ["python", "-m", "s3d_trainer", "--help"]
