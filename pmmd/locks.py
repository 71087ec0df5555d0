"""Lock files on local and shared storage: who owns a folder that a pmmd command writes, and when that owner is
proven gone.

A lock file is a JSON object naming its owner: the machine (host name, boot id, pid namespace), pid, process start
time and Slurm job (id, cluster, restart count), plus what the command adds (a converter's part). It is created
whole by a hard link of a written temporary file (atomic on NFS too, where O_EXCL is not reliable everywhere),
never by a rename, which replaces. A pid is judged only on the machine that wrote it (:func:`owner_gone`); a stale
lock is taken over by a rename within its folder (:meth:`LockFile.take_over`), so of two processes taking over the
same stale lock at once neither removes the lock the other has just made.

Users: the converters' output folders (:class:`pmmd.shards.outdir.OutputLock`, one lock per part) and pmmd-train's
run folders (:class:`RunLock`, one per folder). Only the standard library is imported here.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any, Mapping

from pmmd.io import fsync_path, link_new, move_aside, temp_path


class LockHeld(ValueError):
    """A live (or not provably dead) process holds the lock; the message names it, its lock file and the way out."""


def process_start(pid: int) -> str | None:
    """Start time of ``pid`` (clock ticks since boot, from /proc), to tell a live owner from a reused pid."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def pid_alive(pid: int) -> bool:
    """True if ``pid`` runs on this host (zombies count as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return True


def machine() -> dict[str, Any]:
    """Where this process runs, as far as a pid means anything: host name, boot (a pid of an earlier boot is gone)
    and pid namespace (containers sharing a host name number their processes apart)."""
    def read(path: str) -> str | None:
        try:
            return Path(path).read_text().strip() if not path.startswith("ns:") else str(os.stat(path[3:]).st_ino)
        except OSError:
            return None

    return dict(host=socket.gethostname(), boot=read("/proc/sys/kernel/random/boot_id"),
                pid_ns=read("ns:/proc/self/ns/pid"))


def slurm_job() -> dict[str, Any] | None:
    """This process's Slurm job (id, cluster, restart count: a requeued job keeps its id and counts up), if any."""
    job = os.environ.get("SLURM_JOB_ID", "").strip()
    if not job:
        return None
    try:
        restart = int(os.environ.get("SLURM_RESTART_COUNT") or 0)
    except ValueError:
        restart = 0
    return dict(job=job, cluster=os.environ.get("SLURM_CLUSTER_NAME"), restart=restart)


def owner_gone(info: Mapping[str, Any], here: Mapping[str, Any], job: Mapping[str, Any] | None) -> str | None:
    """Why the process that wrote lock ``info`` is known to be gone (a short phrase), or None while it may live.

    A later run of the same Slurm job proves it gone on any host (Slurm ends a job before it starts it again after
    a requeue or a node failure). Otherwise a pid is checked only on the machine that wrote it (same host name,
    boot and pid namespace); a lock of another host is never judged by a pid here, only a reboot of this host name
    proves its owner gone.
    """
    pid = info.get("pid")
    theirs = info.get("slurm")
    if job and isinstance(theirs, Mapping) and (theirs.get("job"), theirs.get("cluster")) == (
            job["job"], job["cluster"]) and isinstance(theirs.get("restart"), int) and \
            theirs["restart"] < job["restart"]:
        return f"Slurm job {job['job']} on {info.get('host')} before its requeue (restart {theirs['restart']})"
    if info.get("host") != here["host"]:
        return None
    if info.get("boot") and here["boot"] and info["boot"] != here["boot"]:
        return f"pid {pid} of an earlier boot of this host"
    if info.get("pid_ns") and here["pid_ns"] and info["pid_ns"] != here["pid_ns"]:
        return None  # another container with this host name: its pids are not ours to check
    if isinstance(pid, int) and (not pid_alive(pid) or process_start(pid) != info.get("start")):
        return f"pid {pid}, no longer running"
    return None


def read_lock(path: Path) -> dict[str, Any] | None:
    """The owner recorded in a lock file; None where there is no such file, ``{}`` for a damaged one (lock files
    are created whole, so such a file is treated as held)."""
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return {}
    return info if isinstance(info, dict) else {}


def describe_owner(info: Mapping[str, Any]) -> str:
    """``pid N on HOST since TIME[, Slurm job J]`` of a lock's owner."""
    who = f"pid {info.get('pid', '?')} on {info.get('host', '?')} since {info.get('since', '?')}"
    job = info.get("slurm") if isinstance(info.get("slurm"), dict) else None
    return f"{who}, Slurm job {job.get('job')}" if job else who


class LockFile:
    """One lock file of this process: its owner record (``info``: the machine, pid, start time, Slurm job, time and
    ``extra``), created whole (:meth:`create`), taken over from a proven-dead owner (:meth:`take_over`) and removed
    when it is still ours (:meth:`release`)."""

    def __init__(self, path: str | os.PathLike, **extra: Any) -> None:
        self.path = Path(path)
        self.here, self.job = machine(), slurm_job()
        self.info = dict(**self.here, pid=os.getpid(), start=process_start(os.getpid()), **extra, slurm=self.job,
                         since=time.strftime("%Y-%m-%d %H:%M:%S"))

    def gone(self, info: Mapping[str, Any]) -> str | None:
        """:func:`owner_gone` of a lock's owner, seen from this process."""
        return owner_gone(info, self.here, self.job)

    def create(self) -> bool:
        """Create the lock file with our info: True, or False if it exists. OSError (e.g. a full disk) leaves no
        lock and no temporary file behind."""
        tmp = temp_path(self.path)
        try:
            with open(tmp, "w", encoding="utf-8") as f:
                json.dump(self.info, f)
            fsync_path(tmp)
            try:
                return link_new(tmp, self.path)
            except FileExistsError:
                return False
            except OSError:  # no hard links here: an exclusive create, then the content
                pass
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                return False
            try:
                with os.fdopen(fd, "w", encoding="utf-8") as f:
                    json.dump(self.info, f)
            except BaseException:
                self.path.unlink(missing_ok=True)
                raise
            return True
        finally:
            tmp.unlink(missing_ok=True)

    def take_over(self, path: Path, info: Mapping[str, Any], why: str, where: str) -> bool:
        """Remove the stale lock ``path`` whose owner ``info`` is gone (``why``), saying so on stderr (``where``:
        the folder as the message names it): True, or False where ``path`` no longer holds ``info`` (another
        process took it over first and holds it now; its lock is put back).

        The file is first renamed aside within its folder and checked there, so a lock created in the meantime by
        another process's takeover is never deleted."""
        aside = move_aside(path)
        if aside is None:
            return False
        try:
            if read_lock(aside) != dict(info):  # not the lock judged stale: give it back
                try:
                    link_new(aside, path)
                except OSError:
                    pass
                return False
        finally:
            aside.unlink(missing_ok=True)
        print(f"{where}: taking over the stale lock {path.name} ({why})", file=sys.stderr)
        return True

    def release(self) -> None:
        """Remove the lock file if it still holds our info."""
        if read_lock(self.path) == self.info:
            try:
                self.path.unlink()
            except OSError:
                pass


class RunLock(LockFile):
    """``with RunLock(folder, what):`` -- at most one process writes ``folder`` (pmmd-train's run folder): the lock
    file ``folder/.pmmd-lock.<what>`` while it runs.

    A lock of a live owner, or of one not proven gone (:func:`owner_gone`), is :class:`LockHeld`; one whose owner
    is gone (this host's pid no longer running, an earlier boot, the same Slurm job before its requeue) is taken
    over with a message.
    """

    def __init__(self, folder: str | os.PathLike, what: str, command: str) -> None:
        self.folder, self.command = Path(folder), command
        super().__init__(self.folder / f".pmmd-lock.{what}")

    def __enter__(self) -> "RunLock":
        for _ in range(5):  # each round: create, else judge the owner; a takeover race costs a round
            if self.create():  # OSError (a full disk, a read-only folder): to the caller
                return self
            info = read_lock(self.path)
            if info is None:  # released meanwhile
                continue
            why = self.gone(info)
            if why is None:
                break
            self.take_over(self.path, info, why, f"{self.command}: {self.folder}")
        owner = describe_owner(read_lock(self.path) or {})
        raise LockHeld(f"{self.folder} is in use by another {self.command} ({owner}, lock file {self.path.name}); "
                       f"wait for it to finish, or delete {self.path} if that run is dead")

    def __exit__(self, *exc: Any) -> None:
        self.release()
