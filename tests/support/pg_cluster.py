"""A throwaway PostgreSQL cluster for the tests: initdb in a temporary folder, one server.

The server refuses to run as root, so under root it runs as the unprivileged ``nobody``
(``runuser``), with the data folder owned by it. It listens on 127.0.0.1 at a free port
(password required: scram) and on a unix socket in the folder (trust, for the admin).

Not pytest-postgresql's process fixture: it runs ``pg_ctl initdb`` and ``pg_ctl start`` as the
current user with no way to name another, and PostgreSQL refuses to run as root (its issues
341 and 455, closed as a container's concern); the tests run as root in CI.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

from proto_support import free_tcp_port  # tests/support is on the path wherever this is


def _bin() -> Path:
    """PostgreSQL 15's server binaries (Debian's layout), else the newest installed."""
    if os.environ.get("GRASPAFF_PG_BIN"):
        return Path(os.environ["GRASPAFF_PG_BIN"])
    found = sorted(Path("/usr/lib/postgresql").glob("*/bin/initdb"),
                   key=lambda p: (p.parent.parent.name != "15", -int(p.parent.parent.name)
                                  if p.parent.parent.name.isdigit() else 0))
    return found[0].parent if found else Path("/usr/lib/postgresql/15/bin")


BIN = _bin()
ADMIN, ADMIN_PW = "graspaff_admin", "s3cret-admin-pw"


def missing() -> str | None:
    """Why no cluster can be started here, or ``None``."""
    for tool in ("initdb", "pg_ctl", "postgres"):
        if not (BIN / tool).exists():
            return f"PostgreSQL server binaries not found in {BIN} (apt-get install postgresql)"
    if os.geteuid() == 0 and not shutil.which("runuser"):
        return "running as root without runuser: cannot start PostgreSQL as another user"
    return None


class Cluster:
    """One server; :meth:`url` gives a database URL; :meth:`stop`/:meth:`start` for faults."""

    def __init__(self):
        self.dir = Path(tempfile.mkdtemp(prefix="graspaff-pg-"))
        self.data = self.dir / "data"
        self.port = free_tcp_port()
        self._as = []
        if os.geteuid() == 0:
            self._as = ["runuser", "-u", "nobody", "--"]
            shutil.chown(self.dir, "nobody")
        os.chmod(self.dir, 0o755)
        pw = self.dir / "pw"
        pw.write_text(ADMIN_PW)
        if self._as:
            shutil.chown(pw, "nobody")
        self._run([str(BIN / "initdb"), "-D", str(self.data), "-U", ADMIN, "--pwfile", str(pw),
                   "--auth-local=trust", "--auth-host=scram-sha-256", "-E", "UTF8",
                   "--no-sync", "--locale=C"])
        with open(self.data / "postgresql.conf", "a") as f:
            f.write(f"\nport = {self.port}\nlisten_addresses = '127.0.0.1'\n"
                    f"unix_socket_directories = '{self.dir}'\nfsync = off\n"
                    "max_connections = 60\nshared_buffers = 16MB\n")
        self.start()

    def _run(self, cmd, check=True):
        return subprocess.run(self._as + cmd, check=check, capture_output=True, text=True,
                              cwd=self.dir)

    def start(self) -> None:
        self._run([str(BIN / "pg_ctl"), "-D", str(self.data), "-l", str(self.dir / "log"),
                   "-w", "-t", "30", "start"])

    def stop(self, mode: str = "fast") -> None:
        self._run([str(BIN / "pg_ctl"), "-D", str(self.data), "-m", mode, "-w", "stop"],
                  check=False)

    def restart(self) -> None:
        self.stop("immediate")
        self.start()

    def url(self, db: str = "postgres", user: str = ADMIN, password: str = ADMIN_PW) -> str:
        return f"postgresql://{user}:{password}@127.0.0.1:{self.port}/{db}"

    def admin(self, sql: str, db: str = "postgres") -> None:
        """Run ``sql`` as the cluster's superuser (autocommit)."""
        import psycopg
        with psycopg.connect(self.url(db), autocommit=True) as c:
            c.execute(sql)

    def new_db(self, prefix: str = "t") -> str:
        """A fresh empty database; its admin URL."""
        name = f"{prefix}_{time.time_ns() % 10**12}_{os.getpid()}"
        self.admin(f"CREATE DATABASE {name}")
        return self.url(name)

    def close(self) -> None:
        self.stop("immediate")
        shutil.rmtree(self.dir, ignore_errors=True)
