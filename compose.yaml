# S3D-OWNS stack: the eclipse/zenoh router, the planner (HTTP :8080) and the sim (MuJoCo Go1); the trainer is
# a batch job under the `trainer` profile.
#
#   export S3D_API_TOKEN=$(openssl rand -hex 16)
#   export S3D_ZENOH_PLANNER_PASSWORD=$(openssl rand -hex 16) S3D_ZENOH_SIM_PASSWORD=$(openssl rand -hex 16)
#   printf 'planner:%s\nsim:%s\n' "$S3D_ZENOH_PLANNER_PASSWORD" "$S3D_ZENOH_SIM_PASSWORD" > docker/zenoh/users.txt
#   make zenoh-certs                               # docker/zenoh/certs/: our CA + the router's TLS certificate
#   docker compose up --build                      # zenoh + planner + sim
#   curl http://127.0.0.1:8080/health              # open; every other route needs the token:
#   curl -H "Authorization: Bearer $S3D_API_TOKEN" http://127.0.0.1:8080/v1/maps
#   docker compose --profile trainer run --rm trainer python -m s3d_trainer eval-policy --quick
#
# The services run as zenoh clients of the router (multicast scouting off: Docker networks drop UDP multicast),
# over TLS: the router listens on tls/ only (docker/zenoh/router-tls.json5) with a certificate for the name `zenoh`
# signed by our own CA (`make zenoh-certs`, git-ignored; the router gets its key, the services only ca.pem, as
# secrets). The router requires a login (user/password from the `zenoh_users` secret, docker/zenoh/users.txt,
# git-ignored) and applies the access control of docker/zenoh/router.json5: only the planner puts plans, only the
# sim puts events, states and liveliness tokens. The planner keeps maps, plans and executions in the
# `planner-data` volume.
# Models: the named volume `models` is mounted at /app/models in every service (S3D_MODELS_DIR). Docker seeds
# it from the image's copy of the repo's models/ when it is first created; the trainer writes into it and the
# planner and sim read it. After pulling new committed models, recreate it: `docker compose down -v`.
# tests/test_compose_static.py checks this file and the Dockerfiles statically (no Docker engine needed).
name: s3d-owns

services:
  zenoh:
    # Same release as the eclipse-zenoh Python package the services use (requirements.lock).
    image: eclipse/zenoh:1.10.2
    # Reachable only on the compose network: no port is published to the host, and the REST plugin (which lets
    # any HTTP client put on any key) is not started. Robots and planners outside join through a planner/sim here.
    command: ["-c", "/etc/zenoh/router-tls.json5", "--listen", "tls/0.0.0.0:7447", "--no-multicast-scouting"]
    volumes:
      - ./docker/zenoh/router-tls.json5:/etc/zenoh/router-tls.json5:ro
    secrets:
      - zenoh_users
      - zenoh_ca
      - zenoh_router_cert
      - zenoh_router_key
    init: true
    restart: unless-stopped

  planner:
    build:
      context: .
      dockerfile: docker/planner.Dockerfile
    image: s3d-owns/planner:latest
    command: ["python", "-m", "s3d_planner", "serve"]
    environment:
      S3D_PLANNER_HOST: 0.0.0.0
      S3D_PLANNER_PORT: "8080"
      # every route but /health needs "Authorization: Bearer $S3D_API_TOKEN" (compose refuses to start without it)
      S3D_API_TOKEN: ${S3D_API_TOKEN:?set S3D_API_TOKEN, e.g. S3D_API_TOKEN=$(openssl rand -hex 16) docker compose up}
      S3D_MODELS_DIR: /app/models
      S3D_DATA_DIR: /app/runs/planner
      S3D_ZENOH_MODE: client
      S3D_ZENOH_CONNECT: tls/zenoh:7447
      S3D_ZENOH_TLS_ROOT_CA: /run/secrets/zenoh_ca
      S3D_ZENOH_MULTICAST: "0"
      S3D_ZENOH_USER: planner
      S3D_ZENOH_PASSWORD: ${S3D_ZENOH_PLANNER_PASSWORD:?set S3D_ZENOH_PLANNER_PASSWORD (and docker/zenoh/users.txt, see the top of compose.yaml)}
    ports:
      - "8080:8080"
    volumes:
      - models:/app/models
      - planner-data:/app/runs
    secrets:
      - zenoh_ca
    depends_on:
      zenoh:
        condition: service_started
    healthcheck:
      # python:3.11-slim has no curl; the standard library probes /health.
      test: ["CMD", "python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8080/health', timeout=4).status == 200 else 1)"]
      interval: 15s
      timeout: 5s
      retries: 3
      start_period: 30s
    # The zenoh session opens at start-up, retrying up to 30 s while the router starts; restart covers longer.
    restart: unless-stopped

  sim:
    build:
      context: .
      dockerfile: docker/sim.Dockerfile
    image: s3d-owns/sim:latest
    command: ["python", "-m", "s3d_sim", "serve", "--robots", "1"]
    environment:
      MUJOCO_GL: egl
      S3D_MODELS_DIR: /app/models
      S3D_ZENOH_MODE: client
      S3D_ZENOH_CONNECT: tls/zenoh:7447
      S3D_ZENOH_TLS_ROOT_CA: /run/secrets/zenoh_ca
      S3D_ZENOH_MULTICAST: "0"
      S3D_ZENOH_USER: sim
      S3D_ZENOH_PASSWORD: ${S3D_ZENOH_SIM_PASSWORD:?set S3D_ZENOH_SIM_PASSWORD (and docker/zenoh/users.txt, see the top of compose.yaml)}
    volumes:
      - models:/app/models
    secrets:
      - zenoh_ca
    depends_on:
      zenoh:
        condition: service_started
    healthcheck:
      # Healthy when the robot's liveliness token is visible through the router (the path a planner uses).
      test: ["CMD", "python", "/app/docker/healthcheck_sim.py", "--min-robots", "1"]
      interval: 20s
      timeout: 10s
      retries: 3
      start_period: 60s
    restart: unless-stopped

  trainer:
    profiles: [trainer]
    build:
      context: .
      dockerfile: docker/trainer.Dockerfile
    image: s3d-owns/trainer:latest
    command: ["python", "-m", "s3d_trainer", "policy", "--stage", "1"]
    environment:
      MUJOCO_GL: egl
      S3D_MODELS_DIR: /app/models
    volumes:
      - models:/app/models
      - runs:/app/runs

volumes:
  models: {}
  runs: {}
  planner-data: {}

secrets:
  zenoh_users:
    file: ./docker/zenoh/users.txt
  # made by `make zenoh-certs` (python3 shared/s3d_shared/certs.py --out docker/zenoh/certs)
  zenoh_ca:
    file: ./docker/zenoh/certs/ca.pem
  zenoh_router_cert:
    file: ./docker/zenoh/certs/router.pem
  zenoh_router_key:
    file: ./docker/zenoh/certs/router.key
