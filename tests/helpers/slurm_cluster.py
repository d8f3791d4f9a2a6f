"""A one-node SLURM cluster on loopback, for tests/workflow/test_slurm.py and for trying the
``profiles/slurm`` profile by hand.

    python3 tests/helpers/slurm_cluster.py start DIR    # then: export SLURM_CONF=DIR/slurm.conf
    python3 tests/helpers/slurm_cluster.py stop DIR

Everything lives under DIR: a private munge key and socket, ``slurm.conf``, state, spool,
logs and pid files. ``munged`` runs as the munge user; ``slurmctld`` and ``slurmd`` run as
root. The daemons listen on 127.0.0.1 only, on ports picked free at start, so a system
SLURM or munge (if any) is neither used nor disturbed. ``stop`` cancels the jobs of this
cluster and ends exactly the daemons whose pid files are under DIR.

Needs root and Debian's ``slurm-wlm`` and ``munge`` (``apt-get install -y slurm-wlm munge``;
SLURM 22.05 on bookworm). :func:`missing` says what is absent, for a clean skip.
"""

from __future__ import annotations

import os
import pwd
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

NODE = "granular0"
PARTITION = "debug"
# daemon -> (pid file under DIR, the name its /proc/PID/comm must show)
DAEMONS = {
    "slurmd": ("run/slurmd.pid", "slurmd"),
    "slurmctld": ("run/slurmctld.pid", "slurmctld"),
    "munged": ("munge/munged.pid", "munged"),
}
COMMANDS = ("munged", "slurmctld", "slurmd", "sbatch", "squeue", "scontrol", "scancel", "srun")


def missing() -> str | None:
    """Why a cluster cannot be started here, or None."""
    if os.geteuid() != 0:
        return "needs root (slurmctld/slurmd run as root, munged as the munge user)"
    absent = [c for c in COMMANDS if _which(c) is None]
    if absent:
        return f"not installed: {', '.join(absent)} (apt-get install -y slurm-wlm munge)"
    try:
        pwd.getpwnam("munge")
    except KeyError:
        return "no munge user (apt-get install -y munge)"
    return None


def _which(cmd: str) -> str | None:
    return shutil.which(cmd) or shutil.which(cmd, path="/usr/sbin:/sbin:/usr/bin")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _real_memory_mb() -> int:
    """MemTotal in MB, less a margin for the system (10 %, at least 512 MB)."""
    with open("/proc/meminfo") as f:
        for line in f:
            if line.startswith("MemTotal:"):
                total = int(line.split()[1]) // 1024
                return max(256, total - max(512, total // 10))
    raise RuntimeError("no MemTotal in /proc/meminfo")


def env(d: Path) -> dict[str, str]:
    """Environment for the client commands (sbatch, squeue, ...) and for Snakemake:
    SLURM_CONF, and DIR/bin first on PATH (see :func:`write_srun_wrapper`)."""
    e = dict(os.environ)
    e["SLURM_CONF"] = str(Path(d) / "slurm.conf")
    e["PATH"] = f"{Path(d) / 'bin'}{os.pathsep}{e.get('PATH', '')}"
    return e


def write_srun_wrapper(d: Path) -> Path:
    """DIR/bin/srun: the real srun with SLURM_CONF set.

    Inside a job the executor's jobstep plugin (snakemake-executor-plugin-slurm-jobstep
    0.6) starts the rule with ``srun`` in an environment stripped of every ``SLURM_*``
    variable but the job's identity, SLURM_CONF included; srun then looks for
    /etc/slurm/slurm.conf or a DNS SRV record. A real cluster has one of those; this one
    keeps its config under DIR, so srun is found on PATH (which the jobs inherit) as this
    wrapper.
    """
    d = Path(d)
    (d / "bin").mkdir(exist_ok=True)
    real = _which("srun")
    w = d / "bin" / "srun"
    w.write_text(f'#!/bin/sh\nSLURM_CONF="{d}/slurm.conf" exec "{real}" "$@"\n')
    w.chmod(0o755)
    return w


def write_conf(d: Path) -> Path:
    d = Path(d)
    host = socket.gethostname().split(".")[0]
    node = f"CPUs={_cpus()} RealMemory={_real_memory_mb()}"
    conf = f"""\
# one-node SLURM on loopback, written by tests/helpers/slurm_cluster.py
ClusterName=granular-test
SlurmctldHost={host}(127.0.0.1)
SlurmctldPort={_free_port()}
SlurmdPort={_free_port()}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={d}/munge/munge.socket
MpiDefault=none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SwitchType=switch/none
PlugStackConfig={d}/plugstack.conf
SlurmdParameters=config_overrides
ReturnToService=2
# finished jobs stay visible to squeue for 10 min: the executor's status queries use squeue
MinJobAge=600
KillWait=5
InactiveLimit=0
SlurmctldTimeout=60
SlurmdTimeout=120
StateSaveLocation={d}/state
SlurmdSpoolDir={d}/spool/%n
SlurmctldPidFile={d}/{DAEMONS["slurmctld"][0]}
SlurmdPidFile={d}/{DAEMONS["slurmd"][0]}
SlurmctldLogFile={d}/log/slurmctld.log
SlurmdLogFile={d}/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
NodeName={NODE} NodeAddr=127.0.0.1 NodeHostname={host} {node} State=UNKNOWN
PartitionName={PARTITION} Nodes={NODE} Default=YES MaxTime=INFINITE State=UP
"""
    path = d / "slurm.conf"
    path.write_text(conf)
    return path


def _run(cmd, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60, **kw)


def _log_tail(path: Path, n: int = 30) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return f"(no {path})"


def _wait(pred, timeout: float, what: str, logs: list[Path]) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return
        time.sleep(0.5)
    tails = "\n".join(f"--- {p}\n{_log_tail(p)}" for p in logs)
    raise RuntimeError(f"{what} within {timeout:.0f} s\n{tails}")


def start(d: Path, timeout: float = 90) -> dict[str, str]:
    """Bring the cluster up under ``d``; returns the client environment (SLURM_CONF).

    Raises RuntimeError (with the daemons' log tails) if the node is not idle in time;
    call :func:`stop` in any case.
    """
    reason = missing()
    if reason:
        raise RuntimeError(reason)
    d = Path(d).resolve()
    munge = pwd.getpwnam("munge")
    d.mkdir(parents=True, exist_ok=True)
    os.chmod(d, 0o755)  # munged (not root) must traverse it
    for sub in ("state", "spool", "log", "run"):
        (d / sub).mkdir(exist_ok=True)
    md = d / "munge"
    md.mkdir(exist_ok=True)
    os.chown(md, munge.pw_uid, munge.pw_gid)
    os.chmod(md, 0o755)  # like /run/munge: clients must reach the socket
    (d / "plugstack.conf").write_text("")

    key = md / "munge.key"
    if not key.exists():
        if _which("mungekey"):
            r = _run([_which("mungekey"), "--create", "--keyfile", str(key)])
            if r.returncode != 0:
                raise RuntimeError(f"mungekey failed: {r.stderr}")
        else:  # older munge: create-munge-key writes /etc only; a random key does as well
            key.write_bytes(os.urandom(1024))
        os.chown(key, munge.pw_uid, munge.pw_gid)
        os.chmod(key, 0o400)

    conf = write_conf(d)
    write_srun_wrapper(d)
    e = env(d)

    r = _run(
        [
            _which("munged"),
            f"--socket={md}/munge.socket",
            f"--key-file={key}",
            f"--pid-file={d / DAEMONS['munged'][0]}",
            f"--log-file={md}/munged.log",
            f"--seed-file={md}/munged.seed",
        ],
        user=munge.pw_uid,
        group=munge.pw_gid,
        extra_groups=[],
        cwd=md,
    )
    if r.returncode != 0:
        raise RuntimeError(f"munged failed: {r.stderr}{_log_tail(md / 'munged.log')}")

    r = _run([_which("slurmctld"), "-f", str(conf)], env=e)
    if r.returncode != 0:
        raise RuntimeError(f"slurmctld failed: {r.stderr}{_log_tail(d / 'log/slurmctld.log')}")
    _wait(
        lambda: _run(["scontrol", "ping"], env=e).stdout.find("UP") >= 0,
        timeout,
        "slurmctld did not answer",
        [d / "log/slurmctld.log"],
    )
    r = _run([_which("slurmd"), "-f", str(conf), "-N", NODE], env=e)
    if r.returncode != 0:
        raise RuntimeError(f"slurmd failed: {r.stderr}{_log_tail(d / 'log/slurmd.log')}")

    def idle():
        out = _run(["sinfo", "-h", "-n", NODE, "-o", "%T"], env=e).stdout.strip()
        return out.startswith("idle")

    _wait(idle, timeout, "the node is not idle", [d / "log/slurmctld.log", d / "log/slurmd.log"])
    return e


def _alive(pid: int, comm: str) -> bool:
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip() == comm
    except OSError:
        return False


def _pid_of(d: Path, name: str) -> int | None:
    """The pid in ``name``'s pid file under ``d`` if that process is alive and is ``name``."""
    pidfile, comm = DAEMONS[name]
    try:
        pid = int((Path(d) / pidfile).read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None
    return pid if _alive(pid, comm) else None


def stop(d: Path, timeout: float = 20) -> list[str]:
    """Cancel this cluster's jobs, then end the daemons started under ``d`` (by their pid
    files, each checked against its process name). Returns what was stopped."""
    d = Path(d).resolve()
    stopped = []
    if _pid_of(d, "slurmctld") is not None and _which("scancel"):
        e = env(d)
        try:
            _run(["scancel", "--full", "--partition", PARTITION], env=e)
            t0 = time.monotonic()
            while time.monotonic() - t0 < timeout:
                q = _run(["squeue", "-h", "-t", "PD,R,CG", "-o", "%i"], env=e)
                if q.returncode != 0 or not q.stdout.strip():
                    break
                time.sleep(0.5)
        except (OSError, subprocess.TimeoutExpired):
            pass
    for name, (_, comm) in DAEMONS.items():  # slurmd, slurmctld, then munged
        pid = _pid_of(d, name)
        if pid is None:
            continue
        os.kill(pid, signal.SIGTERM)
        t0 = time.monotonic()
        while _alive(pid, comm) and time.monotonic() - t0 < timeout:
            time.sleep(0.2)
        if _alive(pid, comm):
            os.kill(pid, signal.SIGKILL)
        stopped.append(f"{name} ({pid})")
    return stopped


def main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] not in ("start", "stop"):
        print(__doc__.split("\n\n")[1], file=sys.stderr)
        return 2
    action, d = argv
    if action == "start":
        try:
            start(Path(d))
        except RuntimeError as err:
            print(f"slurm_cluster: {err}", file=sys.stderr)
            stop(Path(d))
            return 1
        e = env(Path(d).resolve())
        print(f"export SLURM_CONF={e['SLURM_CONF']} PATH={Path(d).resolve() / 'bin'}:$PATH")
        return 0
    print("stopped: " + (", ".join(stop(Path(d))) or "nothing"))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
