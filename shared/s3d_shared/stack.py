"""The embedded stack (``make serve``): our zenoh router, the planner and the sim as supervised local processes.

Each runs as its own process (``python -m ...``), the services in zenoh client mode connected to the router on
127.0.0.1. Settings pass through the environment (``S3D_*``). A process that exits is logged and restarted with
exponential backoff (1 s, doubling to ``MAX_BACKOFF_S``; a run longer than ``STABLE_S`` resets it) while the
others keep serving. Ctrl-C or SIGTERM stops all of them. No service is imported.

Access control as in compose: at start the stack makes a random password for each of ``planner``, ``sim`` and
``observer`` (``USERS``) and writes the ``user:password`` dictionary to ``users.txt`` (mode 0600) in a private
temporary directory (mode 0700, removed at exit; its path is logged). The router runs the shipped ACL config
(``docker/zenoh/router.json5``, or ``$S3D_ZENOH_ROUTER_CONFIG``) with that dictionary, and each service gets only its
own login (``S3D_ZENOH_USER`` / ``S3D_ZENOH_PASSWORD``): a session without one is refused, and only the planner
puts plans, only the sim events and states. ``observer`` is for dashboards and tests (read its password from the
file). ``S3D_STACK_ZENOH_AUTH=0`` runs the router without login or ACL instead (everything still on 127.0.0.1).
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from s3d_shared.router import DEFAULT_LISTEN

MAX_BACKOFF_S = 30.0
STABLE_S = 60.0
#: The zenoh users of the embedded stack, as in ``docker/zenoh/router.json5``'s ACL.
USERS = ("planner", "sim", "observer")
#: The router config the stack runs (the one compose runs), found next to the sources in a checkout.
SHIPPED_ROUTER_CONFIG = Path(__file__).resolve().parents[2] / "docker" / "zenoh" / "router.json5"


def _log(msg: str) -> None:
    print(f"s3d stack: {msg}", flush=True)


@dataclass
class Child:
    """One supervised process: its command, the live ``Popen`` and its restart bookkeeping."""

    name: str
    cmd: list[str]
    env: dict[str, str]
    proc: subprocess.Popen | None = None
    started_at: float = 0.0
    restarts: int = 0
    backoff_s: float = 1.0
    restart_at: float | None = None

    def start(self) -> None:
        self.proc = subprocess.Popen(self.cmd, env=self.env)
        self.started_at = time.monotonic()
        self.restart_at = None
        _log(f"started {self.name} (pid {self.proc.pid})")

    def poll(self, now: float) -> None:
        """Notice an exit and schedule the restart; start it when its backoff is over."""
        if self.proc is not None and self.proc.poll() is not None and self.restart_at is None:
            code = self.proc.returncode
            if now - self.started_at >= STABLE_S:
                self.backoff_s = 1.0
            self.restart_at = now + self.backoff_s
            _log(f"{self.name} (pid {self.proc.pid}) exited with {code}; restarting in {self.backoff_s:.0f} s")
            self.backoff_s = min(2.0 * self.backoff_s, MAX_BACKOFF_S)
        if self.restart_at is not None and now >= self.restart_at:
            self.restarts += 1
            self.start()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()

    def wait(self) -> None:
        if self.proc is None:
            return
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def auth_enabled(env: dict[str, str]) -> bool:
    """``S3D_STACK_ZENOH_AUTH`` (default on): ``0``/``false``/``no``/``off`` runs the router without login or ACL."""
    return env.get("S3D_STACK_ZENOH_AUTH", "1").strip().lower() not in ("0", "false", "no", "off")


def write_logins(directory: str | os.PathLike) -> dict[str, str]:
    """A fresh random password per ``USERS`` entry, written as ``user:password`` lines to ``directory/users.txt``
    (created mode 0600, never readable by anyone else); returns them."""
    logins = {u: secrets.token_urlsafe(24) for u in USERS}
    path = Path(directory) / "users.txt"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write("".join(f"{u}:{p}\n" for u, p in logins.items()))
    return logins


def children(env_in: dict[str, str] | None = None, secrets_dir: str | os.PathLike | None = None) -> list[Child]:
    """The router, planner and sim, in start order, with the environment that wires them to the router. With
    ``secrets_dir`` (access control on), the logins are written there and the router runs the ACL config."""
    e = dict(os.environ if env_in is None else env_in)
    listen = e.get("S3D_ZENOH_ROUTER_LISTEN", DEFAULT_LISTEN)
    env = {**e, "S3D_ZENOH_MODE": "client", "S3D_ZENOH_CONNECT": listen}
    env.pop("S3D_ZENOH_LISTEN", None)
    robots = e.get("S3D_SIM_ROBOTS", "1")
    py = sys.executable
    router_cmd = [py, "-m", "s3d_shared.router", "--listen", listen]
    envs = {name: dict(env) for name in ("router", "planner", "sim")}
    if secrets_dir is not None:
        config = e.get("S3D_ZENOH_ROUTER_CONFIG") or str(SHIPPED_ROUTER_CONFIG)
        if not Path(config).is_file():
            raise FileNotFoundError(f"no zenoh router config at {config}: set S3D_ZENOH_ROUTER_CONFIG, or "
                                    "S3D_STACK_ZENOH_AUTH=0 to run without access control")
        logins = write_logins(secrets_dir)
        users = str(Path(secrets_dir) / "users.txt")
        router_cmd += ["--config", config, "--cfg", f"transport/auth/usrpwd/dictionary_file:{json.dumps(users)}"]
        for name in ("planner", "sim"):
            envs[name].update(S3D_ZENOH_USER=name, S3D_ZENOH_PASSWORD=logins[name])
        for k in ("S3D_ZENOH_USER", "S3D_ZENOH_PASSWORD", "S3D_ZENOH_ROUTER_CONFIG"):
            envs["router"].pop(k, None)  # the router reads its config from the command line only
    else:
        for name in ("planner", "sim"):  # no login without a login-checking router
            envs[name].pop("S3D_ZENOH_USER", None)
            envs[name].pop("S3D_ZENOH_PASSWORD", None)
    return [
        Child("router", router_cmd, envs["router"]),
        Child("planner", [py, "-m", "s3d_planner", "serve"], envs["planner"]),
        Child("sim", [py, "-m", "s3d_sim", "serve", "--robots", robots], envs["sim"]),
    ]


def main() -> int:
    secrets_dir = tempfile.mkdtemp(prefix="s3d-stack-zenoh-") if auth_enabled(dict(os.environ)) else None  # 0700
    try:
        kids = children(secrets_dir=secrets_dir)
    except BaseException:
        if secrets_dir is not None:
            shutil.rmtree(secrets_dir, ignore_errors=True)
        raise
    stopping = False

    def stop(*_: object) -> None:
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    try:
        kids[0].start()
        time.sleep(1.0)  # let the router bind before the clients connect (they also retry)
        for c in kids[1:]:
            c.start()
        port = os.environ.get("S3D_PLANNER_PORT", "8080")
        listen = kids[0].cmd[kids[0].cmd.index("--listen") + 1]
        access = (f"zenoh logins (planner, sim, observer) in {Path(secrets_dir) / 'users.txt'}, ACL on"
                  if secrets_dir else "zenoh without login or ACL (S3D_STACK_ZENOH_AUTH=0)")
        _log(f"router {listen}, planner http://127.0.0.1:{port}, sim; {access}; supervised; Ctrl-C stops")
        while not stopping:
            now = time.monotonic()
            for c in kids:
                c.poll(now)
            time.sleep(0.2)
    finally:
        for c in reversed(kids):
            c.stop()
        for c in kids:
            c.wait()
        if secrets_dir is not None:
            shutil.rmtree(secrets_dir, ignore_errors=True)
        _log("stopped")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
