"""Static checks of compose.yaml and docker/*.Dockerfile (no Docker engine runs here).

compose.yaml must hold the documented services, ports, environment, healthchecks, profiles and depends_on; each
Dockerfile must build from the repo root: every COPY/ADD source exists and is not dropped by .dockerignore,
every package it pip-installs is a copied folder with a pyproject.toml, torch is the pinned CPU wheel, the image
runs as a non-root user. The environment the compose file sets is fed to the services' real settings classes,
and the sim's container health check is run against a real zenoh session on 127.0.0.1.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import json
import os
import re
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "compose.yaml"
DOCKERFILES = {"planner": ROOT / "docker/planner.Dockerfile", "sim": ROOT / "docker/sim.Dockerfile",
               "trainer": ROOT / "docker/trainer.Dockerfile"}
PACKAGE_OF = {"planner": "s3d_planner", "sim": "s3d_sim", "trainer": "s3d_trainer"}
TORCH_PIN = "torch==2.13.0"
CPU_INDEX = "https://download.pytorch.org/whl/cpu"
ZENOH_ENV = {"S3D_ZENOH_MODE": "client", "S3D_ZENOH_CONNECT": "tls/zenoh:7447",
             "S3D_ZENOH_TLS_ROOT_CA": "/run/secrets/zenoh_ca"}


# ---- parsing helpers --------------------------------------------------------------------------------------------
@dataclass
class Instruction:
    op: str            # upper-case instruction (FROM, COPY, RUN, ...)
    args: str          # the rest of the logical line
    line: int          # 1-based line of its first physical line


@dataclass
class Dockerfile:
    path: Path
    instructions: list[Instruction] = field(default_factory=list)

    def ops(self, op: str) -> list[Instruction]:
        return [i for i in self.instructions if i.op == op]


def parse_dockerfile(path: Path) -> Dockerfile:
    """Logical instructions of a Dockerfile: comments dropped, backslash continuations joined."""
    df = Dockerfile(path)
    buf: list[str] = []
    start = 0
    for n, raw in enumerate(path.read_text().splitlines(), 1):
        stripped = raw.strip()
        if not buf and (not stripped or stripped.startswith("#")):
            continue
        if buf and stripped.startswith("#"):
            continue  # comment lines inside a continued instruction are ignored by Docker too
        if not buf:
            start = n
        if stripped.endswith("\\"):
            buf.append(stripped[:-1].strip())
            continue
        buf.append(stripped)
        text = " ".join(b for b in buf if b)
        buf = []
        op, _, rest = text.partition(" ")
        df.instructions.append(Instruction(op.upper(), rest.strip(), start))
    assert not buf, f"{path}: dangling line continuation"
    return df


def exec_form(args: str) -> list[str] | None:
    """The JSON (exec) form of an instruction's arguments, or None for the shell form."""
    if args.startswith("["):
        val = json.loads(args)
        assert isinstance(val, list) and all(isinstance(v, str) for v in val), args
        return val
    return None


def copy_parts(ins: Instruction) -> tuple[list[str], list[str], str]:
    """(flags, sources, dest) of a COPY/ADD."""
    words = exec_form(ins.args) or shlex.split(ins.args)
    flags = [w for w in words if w.startswith("--")]
    paths = [w for w in words if not w.startswith("--")]
    assert len(paths) >= 2, f"line {ins.line}: {ins.op} needs a source and a destination"
    return flags, paths[:-1], paths[-1]


def dockerignore_patterns() -> list[tuple[bool, re.Pattern[str]]]:
    """(negated, regex) per .dockerignore line, in order (Docker: the last matching line decides)."""
    out = []
    for raw in (ROOT / ".dockerignore").read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        neg = line.startswith("!")
        pat = line[1:] if neg else line
        pat = pat.strip("/")
        rx = ""
        i = 0
        while i < len(pat):
            if pat.startswith("**/", i):
                rx += "(?:.*/)?"
                i += 3
            elif pat.startswith("**", i):
                rx += ".*"
                i += 2
            elif pat[i] == "*":
                rx += "[^/]*"
                i += 1
            elif pat[i] == "?":
                rx += "[^/]"
                i += 1
            else:
                rx += re.escape(pat[i])
                i += 1
        out.append((neg, re.compile(rx + r"\Z")))
    return out


def ignored(rel: str, patterns: list[tuple[bool, re.Pattern[str]]]) -> bool:
    """Whether .dockerignore drops ``rel`` (a path relative to the context) or a folder above it."""
    parts = PurePosixPath(rel).parts
    state = False
    for k in range(1, len(parts) + 1):
        prefix = "/".join(parts[:k])
        for neg, rx in patterns:
            if rx.match(prefix):
                state = not neg
        if state:
            return True
    return state


def files_under(rel: str) -> list[str]:
    """Files (relative paths) a COPY of ``rel`` would take from the context, before .dockerignore."""
    p = ROOT / rel
    if p.is_file():
        return [rel]
    return [str(f.relative_to(ROOT)) for f in p.rglob("*") if f.is_file()]


def image_paths(df: Dockerfile) -> list[tuple[str, str, int]]:
    """(image dest dir/file, context source, line) of every COPY, with WORKDIR applied to relative dests."""
    workdir = "/"
    out = []
    for ins in df.instructions:
        if ins.op == "WORKDIR":
            workdir = str(PurePosixPath(workdir) / ins.args)
        elif ins.op in ("COPY", "ADD"):
            flags, srcs, dest = copy_parts(ins)
            if any(f.startswith("--from") for f in flags):
                continue
            d = PurePosixPath(workdir) / dest
            for s in srcs:
                out.append((str(d), s.rstrip("/") or ".", ins.line))
    return out


def to_context(df: Dockerfile, image_path: str, before_line: int) -> str | None:
    """The context path that ``image_path`` was copied from before ``before_line`` (None if never copied)."""
    best: str | None = None
    for dest, src, line in image_paths(df):
        if line >= before_line:
            continue
        d = dest.rstrip("/")
        if (ROOT / src).is_dir() and (image_path == d or image_path.startswith(d + "/")):
            best = str(PurePosixPath(src) / PurePosixPath(image_path).relative_to(d))
        elif (ROOT / src).is_file() and image_path in (d, str(PurePosixPath(d) / PurePosixPath(src).name)):
            best = src
    return best


def pip_installs(df: Dockerfile) -> list[tuple[list[str], int]]:
    """The argument lists of every ``pip install`` in RUN instructions, with their line."""
    out = []
    for ins in df.ops("RUN"):
        for cmd in re.split(r"&&|;", ins.args):
            words = shlex.split(cmd)
            for k in range(len(words) - 1):
                if words[k] == "pip" and words[k + 1] == "install":
                    out.append((words[k + 2:], ins.line))
                elif words[k:k + 4] == ["python", "-m", "pip", "install"]:
                    out.append((words[k + 4:], ins.line))
    return out


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load(COMPOSE.read_text())


@pytest.fixture(scope="module", params=sorted(DOCKERFILES))
def dockerfile(request) -> tuple[str, Dockerfile]:
    return request.param, parse_dockerfile(DOCKERFILES[request.param])


def env_of(svc: dict) -> dict[str, str]:
    env = svc.get("environment", {})
    if isinstance(env, list):
        env = dict(e.split("=", 1) for e in env)
    return {k: str(v) for k, v in env.items()}


def healthcheck_cmd(hc: dict) -> list[str]:
    test = hc["test"]
    assert isinstance(test, list) and test[0] == "CMD", f"healthcheck must use the exec form: {test}"
    return test[1:]


def duration_s(v: str) -> float:
    m = re.fullmatch(r"(\d+(?:\.\d+)?)(ms|s|m|h)", str(v))
    assert m, f"not a compose duration: {v!r}"
    return float(m.group(1)) * {"ms": 1e-3, "s": 1.0, "m": 60.0, "h": 3600.0}[m.group(2)]


# ---- compose.yaml -----------------------------------------------------------------------------------------------
def test_compose_services_and_profiles(compose):
    services = compose["services"]
    assert set(services) == {"zenoh", "planner", "sim", "trainer"}
    assert services["trainer"].get("profiles") == ["trainer"]
    for name in ("zenoh", "planner", "sim"):
        assert "profiles" not in services[name], f"{name} must start with a plain `docker compose up`"


def test_zenoh_router(compose):
    z = compose["services"]["zenoh"]
    image, _, tag = z["image"].partition(":")
    assert image == "eclipse/zenoh"
    # the router is the same release as the Python client library the services use
    assert tag == importlib.metadata.version("eclipse-zenoh")
    assert "ports" not in z, "the router must not be published to the host (anyone could drive the robots)"
    cmd = z["command"]
    assert cmd[cmd.index("--listen") + 1] == "tls/0.0.0.0:7447"  # TLS only: no plain tcp listener
    assert "--rest-http-port" not in cmd, "the REST plugin lets any HTTP client put on any key"
    assert "--no-multicast-scouting" in cmd


def test_planner_service(compose):
    p = compose["services"]["planner"]
    assert p["command"] == ["python", "-m", "s3d_planner", "serve"]
    assert "8080:8080" in [str(x) for x in p["ports"]]
    env = env_of(p)
    assert env["S3D_PLANNER_HOST"] == "0.0.0.0" and env["S3D_PLANNER_PORT"] == "8080"
    assert env["S3D_API_TOKEN"].startswith("${S3D_API_TOKEN:?"), "compose must require a token, not default one"
    assert {k: env[k] for k in ZENOH_ENV} == ZENOH_ENV
    cmd = healthcheck_cmd(p["healthcheck"])
    assert cmd[:2] == ["python", "-c"], "slim images have no curl: the health check is python"
    code = cmd[2]
    compile(code, "<planner healthcheck>", "exec")
    assert "urllib.request" in code and "http://127.0.0.1:8080/health" in code


def test_sim_service(compose):
    s = compose["services"]["sim"]
    assert s["command"] == ["python", "-m", "s3d_sim", "serve", "--robots", "1"]
    env = env_of(s)
    assert {k: env[k] for k in ZENOH_ENV} == ZENOH_ENV
    assert env["MUJOCO_GL"] == "egl"
    cmd = healthcheck_cmd(s["healthcheck"])
    assert cmd[0] == "python"
    # the script the health check runs is copied into the sim image at that path
    sim_df = parse_dockerfile(DOCKERFILES["sim"])
    src = to_context(sim_df, cmd[1], before_line=10**9)
    assert src is not None and (ROOT / src).is_file(), f"{cmd[1]} is not copied into the sim image"
    assert cmd[cmd.index("--min-robots") + 1] == s["command"][-1]


def test_trainer_service(compose):
    t = compose["services"]["trainer"]
    assert t["command"][:3] == ["python", "-m", "s3d_trainer"]
    assert "ports" not in t


def test_healthchecks_well_formed(compose):
    for name in ("planner", "sim"):
        hc = compose["services"][name]["healthcheck"]
        healthcheck_cmd(hc)
        for k in ("interval", "timeout", "start_period"):
            assert duration_s(hc[k]) > 0
        assert duration_s(hc["timeout"]) < duration_s(hc["interval"])
        assert int(hc["retries"]) >= 1


def test_depends_on(compose):
    services = compose["services"]
    for name in ("planner", "sim"):
        assert services[name]["depends_on"]["zenoh"]["condition"] in ("service_started", "service_healthy")
    for name, svc in services.items():
        for dep, spec in (svc.get("depends_on") or {}).items():
            assert dep in services, f"{name} depends on unknown service {dep}"
            assert "profiles" not in services[dep] or "profiles" in svc, f"{name} depends on profiled {dep}"
            cond = spec["condition"]
            assert cond in ("service_started", "service_healthy", "service_completed_successfully")
            if cond == "service_healthy":
                assert "healthcheck" in services[dep], f"{dep} has no healthcheck for {name} to wait on"


def test_models_volume(compose):
    assert "models" in compose["volumes"]
    for name in ("planner", "sim", "trainer"):
        svc = compose["services"][name]
        mounts = [str(v).split(":") for v in svc["volumes"]]
        assert ["models", "/app/models"] in [m[:2] for m in mounts], f"{name} lacks the models volume"
        assert env_of(svc)["S3D_MODELS_DIR"] == "/app/models"
        for m in mounts:
            assert m[0] in compose["volumes"] or m[0].startswith((".", "/")), f"undeclared volume {m[0]}"


def test_build_contexts_exist(compose):
    for name in ("planner", "sim", "trainer"):
        b = compose["services"][name]["build"]
        ctx = (COMPOSE.parent / b["context"]).resolve()
        assert ctx == ROOT, f"{name} must build from the repo root"
        assert (ctx / b["dockerfile"]).resolve() == DOCKERFILES[name]


def test_environment_is_understood_by_the_services(compose, monkeypatch):
    """The names compose sets are the ones the settings classes read (a typo would be silently ignored)."""
    from s3d_planner.settings import PlannerSettings
    from s3d_shared.capability import models_dir
    from s3d_shared.zenoh_io import ZenohSettings
    from s3d_sim.settings import SimSettings

    planner_env = env_of(compose["services"]["planner"])
    for k, v in planner_env.items():
        monkeypatch.setenv(k, v)
    ps = PlannerSettings()
    assert (ps.planner_host, ps.planner_port) == ("0.0.0.0", 8080)
    zs = ZenohSettings.from_env()
    assert (zs.mode, zs.connect, zs.multicast_scouting) == ("client", ["tls/zenoh:7447"], False)
    assert zs.tls_root_ca == "/run/secrets/zenoh_ca"
    zs.config()  # a valid zenoh config
    assert str(models_dir()) == "/app/models"

    for k, v in env_of(compose["services"]["sim"]).items():
        monkeypatch.setenv(k, v)
    ss = SimSettings()
    assert (ss.zenoh_mode, ss.zenoh_connect) == ("client", "tls/zenoh:7447")
    assert ss.zenoh().connect == ["tls/zenoh:7447"] and ss.zenoh().tls_root_ca == "/run/secrets/zenoh_ca"


# ---- Dockerfiles ------------------------------------------------------------------------------------------------
def test_dockerfile_base_and_user(dockerfile):
    name, df = dockerfile
    froms = df.ops("FROM")
    assert len(froms) == 1 and froms[0].args.startswith("python:3.11-slim"), froms
    users = df.ops("USER")
    assert users, f"{name}: no USER (runs as root)"
    assert users[-1].args.split(":")[0] not in ("root", "0")
    # the user exists: created in a RUN before the USER line
    uname = users[-1].args.split(":")[0]
    assert any("useradd" in r.args and uname in r.args.split() and r.line < users[-1].line for r in df.ops("RUN"))


def test_dockerfile_copy_sources_exist(dockerfile):
    name, df = dockerfile
    patterns = dockerignore_patterns()
    for ins in df.ops("COPY") + df.ops("ADD"):
        flags, srcs, _ = copy_parts(ins)
        assert not any(f.startswith("--from") for f in flags), "single-stage images only"
        for s in srcs:
            assert not s.startswith(("/", "..")) and "://" not in s, f"{name}:{ins.line}: {s} is outside the context"
            p = ROOT / s
            assert p.exists(), f"{name}:{ins.line}: COPY source {s} does not exist"
            assert not ignored(s.rstrip("/"), patterns), f"{name}:{ins.line}: .dockerignore drops {s}"
            if p.is_dir():  # the Python sources must survive .dockerignore
                kept = [f for f in files_under(s) if not ignored(f, patterns)]
                py = [f for f in files_under(s) if f.endswith((".py", "pyproject.toml"))]
                assert set(py) <= set(kept) | {f for f in py if "__pycache__" in f}, f"{name}: sources dropped"


def test_dockerfile_pip_installs(dockerfile):
    name, df = dockerfile
    installs = pip_installs(df)
    assert installs, f"{name}: installs nothing"
    # torch first, pinned, from the CPU index, and the same pin as requirements.lock
    first, _ = installs[0]
    assert TORCH_PIN in first and first[first.index("--index-url") + 1] == CPU_INDEX
    req = (ROOT / "requirements.lock").read_text().splitlines()
    assert TORCH_PIN in [r.split("#")[0].strip() for r in req]
    pkgs: set[str] = set()
    for args, line in installs:
        for k, a in enumerate(args):
            if a.startswith("torch") and (args, line) != installs[0]:
                raise AssertionError(f"{name}:{line}: a second torch install ({a})")
            if a == "-r":
                src = to_context(df, args[k + 1], line)
                assert src and (ROOT / src).is_file(), f"{name}:{line}: {args[k + 1]} not copied before use"
            elif a.startswith(("/", "./")) and (k == 0 or args[k - 1] != "-r"):
                src = to_context(df, str(PurePosixPath("/app") / a) if a.startswith("./") else a, line)
                assert src is not None, f"{name}:{line}: {a} is not copied into the image before pip installs it"
                assert (ROOT / src / "pyproject.toml").is_file(), f"{name}:{line}: {src} has no pyproject.toml"
                pkgs.add(src)
    assert {"shared", f"services/{name}"} <= pkgs, f"{name}: must pip install shared and services/{name}"


def test_dockerfile_entrypoint_and_env(dockerfile):
    name, df = dockerfile
    env = " ".join(i.args for i in df.ops("ENV"))
    assert "S3D_MODELS_DIR=/app/models" in env
    assert any(src == "models" and dest == "/app/models" for dest, src, _ in image_paths(df))
    cmd = exec_form(df.ops("CMD")[-1].args)
    assert cmd is not None and cmd[:3] == ["python", "-m", PACKAGE_OF[name]]
    assert (ROOT / f"services/{name}/{PACKAGE_OF[name]}/__main__.py").is_file()
    if name in ("planner", "sim"):
        hc = df.ops("HEALTHCHECK")
        assert hc, f"{name}: no HEALTHCHECK"
        hc_cmd = exec_form(hc[-1].args.split(" CMD ", 1)[1])
        assert hc_cmd and hc_cmd[0] == "python"
        if hc_cmd[1] == "-c":
            compile(hc_cmd[2], f"<{name} HEALTHCHECK>", "exec")
    if name == "planner":
        assert "8080" in [i.args for i in df.ops("EXPOSE")]


def test_sim_image_can_render_headless():
    df = parse_dockerfile(DOCKERFILES["sim"])
    assert "MUJOCO_GL=egl" in " ".join(i.args for i in df.ops("ENV"))
    apt = " ".join(r.args for r in df.ops("RUN") if "apt-get install" in r.args)
    for pkg in ("libegl1", "libosmesa6"):
        assert re.search(rf"\b{pkg}\b", apt), f"sim image lacks {pkg}"


# ---- the sim container's health check, against a real zenoh session ---------------------------------------------
def _load_healthcheck():
    spec = importlib.util.spec_from_file_location("healthcheck_sim", ROOT / "docker/healthcheck_sim.py")
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(mod)
    return mod


def test_sim_healthcheck_sees_liveliness_tokens(monkeypatch):
    from s3d_shared.zenoh_io import ZenohSettings, alive_key, open_session
    from tests.helpers import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    robot = open_session(ZenohSettings(mode="peer", listen=[endpoint]))
    env = {"S3D_ZENOH_MODE": "client", "S3D_ZENOH_CONNECT": endpoint, "S3D_ZENOH_MULTICAST": "0"}
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    hc = _load_healthcheck()
    try:
        assert hc.main(["--min-robots", "1", "--timeout", "1"]) == 1  # no token yet
        token = robot.liveliness().declare_token(alive_key("go1-0"))
        deadline = time.monotonic() + 5.0
        while hc.main(["--min-robots", "1", "--timeout", "1"]) != 0:
            assert time.monotonic() < deadline, "token never seen"
        assert hc.main(["--min-robots", "2", "--timeout", "1"]) == 1
        # as the container runs it: a separate process
        run = subprocess.run([sys.executable, str(ROOT / "docker/healthcheck_sim.py"), "--min-robots", "1"],
                             env={**os.environ, **env}, capture_output=True, text=True,
                             timeout=60)
        assert run.returncode == 0, run.stdout + run.stderr
        assert "go1-0" in run.stdout
        token.undeclare()
        deadline = time.monotonic() + 5.0
        while hc.main(["--min-robots", "1", "--timeout", "1"]) != 1:
            assert time.monotonic() < deadline, "token still seen after undeclare"
    finally:
        robot.close()


def test_sim_healthcheck_without_zenoh(monkeypatch):
    from tests.helpers import free_port

    monkeypatch.setenv("S3D_ZENOH_MODE", "client")
    monkeypatch.setenv("S3D_ZENOH_CONNECT", f"tcp/127.0.0.1:{free_port()}")  # nothing listens there
    assert _load_healthcheck().main(["--timeout", "1"]) == 2


def test_zenoh_access_control_and_planner_data(compose, tmp_path):
    """The router starts from the shipped TLS + ACL config with the users secret and its certificate and key; planner
    and sim trust the CA and log in as themselves (passwords required, never defaulted); the planner's data directory
    is a volume."""
    import zenoh

    from s3d_shared.certs import make_certs

    z = compose["services"]["zenoh"]
    cfg = z["command"][z["command"].index("-c") + 1]
    assert f"./docker/zenoh/router-tls.json5:{cfg}:ro" in z["volumes"] and "zenoh_users" in z["secrets"]
    assert compose["secrets"]["zenoh_users"]["file"] == "./docker/zenoh/users.txt"
    router_cfg = zenoh.Config.from_file(str(ROOT / "docker" / "zenoh" / "router-tls.json5"))  # a valid zenoh config
    assert json.loads(router_cfg.get_json("transport/auth/usrpwd/dictionary_file")) == "/run/secrets/zenoh_users"
    tls = json.loads(router_cfg.get_json("transport/link/tls"))
    made = make_certs(tmp_path, clients=[])  # what `make zenoh-certs` writes, with its default names
    names = subprocess.run(["openssl", "x509", "-in", str(made["router"]), "-noout", "-ext", "subjectAltName"],
                           capture_output=True, text=True, check=True).stdout
    assert "DNS:zenoh" in names, "the services reach the router as tls/zenoh:7447: its certificate must name it"
    for key, name in (("root_ca_certificate", "ca"), ("listen_certificate", "router"),
                      ("listen_private_key", "router_key")):
        secret = tls[key].removeprefix("/run/secrets/")
        assert secret in z["secrets"], f"the router's {key} is no secret of it"
        assert compose["secrets"][secret]["file"] == f"./docker/zenoh/certs/{made[name].name}", secret
    for name in ("planner", "sim"):
        svc = compose["services"][name]
        assert svc["secrets"] == ["zenoh_ca"], f"{name} gets the CA, never the router's key"
        assert env_of(svc)["S3D_ZENOH_TLS_ROOT_CA"] == "/run/secrets/zenoh_ca"
    for name, user in (("planner", "planner"), ("sim", "sim")):
        env = env_of(compose["services"][name])
        assert env["S3D_ZENOH_USER"] == user and env["S3D_ZENOH_PASSWORD"].startswith("${S3D_ZENOH_"), name
        assert ":?" in env["S3D_ZENOH_PASSWORD"], f"{name}: compose must require the password"
    p = compose["services"]["planner"]
    data = env_of(p)["S3D_DATA_DIR"]
    assert any(v.startswith("planner-data:") and data.startswith(v.split(":")[1]) for v in p["volumes"])
