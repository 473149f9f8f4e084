# syntax=docker/dockerfile:1
# S3D-OWNS MuJoCo Go1 simulator (zenoh service). Build from the repo root:
#   docker build -f docker/sim.Dockerfile -t s3d-sim .
FROM python:3.11-slim-bookworm

# Headless rendering (PNG/MP4 of executions): EGL with Mesa's software drivers; OSMesa as the fallback
# (MUJOCO_GL=osmesa).
RUN apt-get update \
    && apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libosmesa6 \
    && rm -rf /var/lib/apt/lists/*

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
COPY services/sim/ /app/services/sim/
RUN pip install -e /app/shared -e /app/services/sim

# Default policy (compose mounts the `models` volume over this, seeded from it).
COPY models/ /app/models/
COPY docker/healthcheck_sim.py /app/docker/healthcheck_sim.py

RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin s3d \
    && mkdir -p /app/runs /app/out \
    && chown -R s3d:s3d /app/models /app/runs /app/out
USER s3d

# Healthy once this process's robots hold their liveliness tokens on zenoh (s3d/robots/*/alive).
HEALTHCHECK --interval=20s --timeout=10s --start-period=60s --retries=3 \
    CMD ["python", "/app/docker/healthcheck_sim.py"]

CMD ["python", "-m", "s3d_sim", "serve", "--robots", "1"]
