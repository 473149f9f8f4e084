"""Certificates for zenoh over TLS: ``python -m s3d_shared.certs --out DIR [--hosts zenoh,localhost,127.0.0.1]
[--clients planner,sim,observer] [--days 825] [--force]`` (``make zenoh-certs`` writes ``docker/zenoh/certs/``).

Makes a private certificate authority and, signed by it, the router's server certificate (its names: ``--hosts``,
DNS names and IP addresses, in the subject alternative names, as rustls checks them) and one client certificate per
``--clients`` name, for mutual TLS (``enable_mtls``). Files, PEM: ``ca.pem`` (give it to every client:
``S3D_ZENOH_TLS_ROOT_CA``), ``ca.key``, ``router.pem`` / ``router.key`` (the router's ``listen_certificate`` /
``listen_private_key``), ``{name}.pem`` / ``{name}.key`` (a client's ``S3D_ZENOH_TLS_CERT`` / ``S3D_ZENOH_TLS_KEY``).
Keys are EC P-256, written mode 0600; certificates 0644. Existing files are kept unless ``--force``: rerunning
never silently replaces a CA that clients already trust.

Needs only the ``openssl`` command (OpenSSL >= 1.1.1); nothing is downloaded.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

DEFAULT_HOSTS = ("zenoh", "localhost", "127.0.0.1")
DEFAULT_CLIENTS = ("planner", "sim", "observer")
DEFAULT_DAYS = 825


def _openssl(*args: str) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise RuntimeError("the openssl command is needed to make certificates")
    r = subprocess.run([exe, *args], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"openssl {args[0]} failed: {r.stderr.strip()}")


def _key(path: Path) -> None:
    """A new EC P-256 private key (PKCS#8 PEM), mode 0600 from the start."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.close(fd)
    os.chmod(path, 0o600)
    _openssl("genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", str(path))
    os.chmod(path, 0o600)


def _san(hosts: list[str]) -> str:
    out = []
    for h in hosts:
        try:
            ipaddress.ip_address(h)
            out.append(f"IP:{h}")
        except ValueError:
            out.append(f"DNS:{h}")
    return ",".join(out)


def _sign(out: Path, name: str, cn: str, ext: str, days: int) -> None:
    """``{name}.key`` and ``{name}.pem``, a leaf certificate for ``cn`` signed by ``ca.pem`` with extensions ``ext``."""
    key, pem = out / f"{name}.key", out / f"{name}.pem"
    _key(key)
    with tempfile.TemporaryDirectory() as td:
        csr, extfile = Path(td) / "req.csr", Path(td) / "ext.cnf"
        extfile.write_text(ext)
        _openssl("req", "-new", "-key", str(key), "-subj", f"/CN={cn}", "-out", str(csr))
        _openssl("x509", "-req", "-in", str(csr), "-CA", str(out / "ca.pem"), "-CAkey", str(out / "ca.key"),
                 "-CAcreateserial", "-CAserial", str(Path(td) / "ca.srl"), "-days", str(days), "-sha256",
                 "-extfile", str(extfile), "-out", str(pem))
    pem.chmod(0o644)


def make_certs(out: str | os.PathLike, hosts: list[str] | tuple[str, ...] = DEFAULT_HOSTS,
               clients: list[str] | tuple[str, ...] = DEFAULT_CLIENTS, days: int = DEFAULT_DAYS,
               force: bool = False) -> dict[str, Path]:
    """Write the CA, the router's certificate for ``hosts`` and one client certificate per name in ``clients`` into
    ``out``; return the written (or kept) files by name (``ca``, ``router``, ``router_key``, ``{client}``,
    ``{client}_key``)."""
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    if not hosts:
        raise ValueError("the router certificate needs at least one host name or address")
    files = {"ca": d / "ca.pem", "ca_key": d / "ca.key"}
    if force or not (files["ca"].exists() and files["ca_key"].exists()):
        _key(files["ca_key"])
        _openssl("req", "-x509", "-new", "-key", str(files["ca_key"]), "-subj", "/CN=s3d-owns zenoh CA",
                 "-days", str(days), "-sha256", "-addext", "basicConstraints=critical,CA:TRUE",
                 "-addext", "keyUsage=critical,keyCertSign,cRLSign", "-out", str(files["ca"]))
        files["ca"].chmod(0o644)
        force = True  # a new CA: everything it signs is new too
    leaves = [("router", hosts[0], f"subjectAltName={_san(list(hosts))}\nextendedKeyUsage=serverAuth\n")]
    leaves += [(c, c, "extendedKeyUsage=clientAuth\n") for c in clients]
    for name, cn, ext in leaves:
        if not name.replace("-", "").replace("_", "").isalnum():
            raise ValueError(f"bad certificate name {name!r}")
        pem, key = d / f"{name}.pem", d / f"{name}.key"
        if force or not (pem.exists() and key.exists()):
            _sign(d, name, cn, "basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\n" + ext,
                  days)
        files[name], files[f"{name}_key"] = pem, key
    return files


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="s3d_shared.certs", description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="directory for the PEM files")
    ap.add_argument("--hosts", default=",".join(DEFAULT_HOSTS),
                    help="the router's DNS names and IP addresses, comma-separated (the first is its CN)")
    ap.add_argument("--clients", default=",".join(DEFAULT_CLIENTS),
                    help="client certificates to make (mutual TLS), comma-separated; '' for none")
    ap.add_argument("--days", type=int, default=DEFAULT_DAYS)
    ap.add_argument("--force", action="store_true", help="replace existing files (a new CA)")
    a = ap.parse_args(argv)
    split = lambda s: [x.strip() for x in s.split(",") if x.strip()]  # noqa: E731
    files = make_certs(a.out, split(a.hosts), split(a.clients), a.days, a.force)
    for name, path in files.items():
        print(f"{name}: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
