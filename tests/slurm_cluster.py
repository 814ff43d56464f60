"""A throw-away one-node SLURM cluster in a directory, for tests/test_slurm.py.

Debian's ``slurm-wlm`` and ``munge`` packages provide the daemons
(``apt-get install slurm-wlm munge``); everything they write lives under the directory
given: a generated munge key, munged's socket, pid, log and seed files, slurm.conf,
slurmctld's state, slurmd's spool, the pid and log files and a job completion log. Nothing
under /etc, /run or /var is read or written (the daemons run as root, ``SlurmUser=root``).

The node is this machine with its real CPU layout and memory (``slurmd -C``), in two
partitions, ``cpu`` (the default) and ``gpu``. The node declares one GPU as a GRES whose
device file is ``/dev/null`` (slurmd drops a GPU without a file), so a job asking for
``--gres=gpu:1`` is scheduled as on a GPU node; there is no GPU (``task/none`` binds no
device; the job sees ``CUDA_VISIBLE_DEVICES=0``).

``MinJobAge`` is an hour, so that ``squeue --states=all`` and ``scontrol show job`` still
know a finished job (there is no accounting database: ``sacct`` cannot answer), and
``jobcomp/filetxt`` writes one line per finished job (its partition, state, exit code) to
``jobcomp.txt``.

Run as a script to bring a cluster up by hand and keep it until Ctrl-C:
``python tests/slurm_cluster.py /tmp/slurm`` (then ``export SLURM_CONF=/tmp/slurm/slurm.conf``).
"""
from __future__ import annotations

import contextlib
import getpass
import os
import re
import shutil
import signal
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

DAEMONS = ("munged", "slurmctld", "slurmd")
CLIENTS = ("sinfo", "sbatch", "srun", "squeue", "scontrol", "scancel")


def missing_programs() -> list[str]:
    """The daemons and client commands this module needs that are not installed."""
    path = os.environ.get("PATH", "") + os.pathsep + "/usr/sbin" + os.pathsep + "/sbin"
    return [p for p in DAEMONS + CLIENTS if shutil.which(p, path=path) is None]


def _exe(name: str) -> str:
    path = os.environ.get("PATH", "") + os.pathsep + "/usr/sbin" + os.pathsep + "/sbin"
    exe = shutil.which(name, path=path)
    if exe is None:
        raise FileNotFoundError(f"{name} is not installed (apt-get install slurm-wlm munge)")
    return exe


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def node_line() -> str:
    """``NodeName=... CPUs=... RealMemory=...`` of this machine, as ``slurmd -C`` reports it."""
    out = subprocess.run([_exe("slurmd"), "-C"], capture_output=True, text=True, check=True).stdout
    line = next(ln for ln in out.splitlines() if ln.startswith("NodeName="))
    return line.strip()


@dataclass
class Cluster:
    root: Path
    conf: Path
    node: str
    env: dict            # os.environ plus SLURM_CONF: what a client command (or Snakemake) needs
    jobcomp: Path        # one line per finished job
    logs: dict           # daemon name -> its log file

    def run(self, *cmd: str, check: bool = True, timeout: float = 60) -> str:
        res = subprocess.run(list(cmd), env=self.env, capture_output=True, text=True, timeout=timeout)
        if check and res.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} exited {res.returncode}: {res.stdout}{res.stderr}")
        return res.stdout

    def jobs(self) -> list[dict]:
        """Every job slurmctld still knows (``scontrol show job -o``; MinJobAge keeps finished
        ones an hour), each a dict of its ``Key=Value`` fields (JobId, JobName, Comment,
        Partition, JobState, ExitCode, TresPerNode, ...)."""
        out = self.run("scontrol", "show", "job", "-o", check=False)
        jobs = []
        for line in out.splitlines():
            if not line.startswith("JobId="):
                continue
            # Key=Value pairs split at white space (a value with a space, which none of the
            # fields above has, keeps its first word)
            fields = dict(m.groups() for m in re.finditer(r"(?:^|\s)([A-Za-z/:_]+)=(\S*)", line))
            jobs.append(fields)
        return jobs

    def completions(self) -> list[dict]:
        """The job completion log (``jobcomp/filetxt``): one dict per finished job."""
        if not self.jobcomp.is_file():
            return []
        return [dict(re.findall(r"(\w+)=(\S*)", line)) for line in self.jobcomp.read_text().splitlines() if line]


def write_config(root: Path) -> tuple[Path, str]:
    """slurm.conf and gres.conf under root; returns (slurm.conf, node name)."""
    nl = node_line()
    node = re.match(r"NodeName=(\S+)", nl).group(1)
    for sub in ("state", "spool", "log", "munge"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    ctld_port, d_port = _free_port(), _free_port()
    # `slurmd -C`'s line minus its UpTime, with the count-only GPU
    node_def = " ".join(f for f in nl.split() if not f.startswith("UpTime=")) + " Gres=gpu:1 State=UNKNOWN"
    conf = root / "slurm.conf"
    conf.write_text(f"""\
# one-node test cluster written by tests/slurm_cluster.py
ClusterName=ectlabtest
SlurmctldHost={node}
SlurmctldPort={ctld_port}
SlurmdPort={d_port}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={root}/munge/munge.socket
StateSaveLocation={root}/state
SlurmdSpoolDir={root}/spool
SlurmctldPidFile={root}/slurmctld.pid
SlurmdPidFile={root}/slurmd.pid
SlurmctldLogFile={root}/log/slurmctld.log
SlurmdLogFile={root}/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
SchedulerType=sched/backfill
GresTypes=gpu
MpiDefault=none
MailProg=/bin/true
ReturnToService=2
MinJobAge=3600
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/filetxt
JobCompLoc={root}/log/jobcomp.txt
{node_def}
PartitionName=cpu Nodes={node} Default=YES MaxTime=INFINITE State=UP
PartitionName=gpu Nodes={node} MaxTime=INFINITE State=UP
""")
    (root / "gres.conf").write_text(f"NodeName={node} Name=gpu File=/dev/null\n")
    return conf, node


def _wait(pred, what: str, timeout: float, logs: dict):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return
        time.sleep(0.5)
    tails = "\n".join(f"--- {name} ({p}):\n" + (p.read_text()[-3000:] if p.is_file() else "(no log)")
                      for name, p in logs.items())
    raise RuntimeError(f"timed out after {timeout:.0f} s waiting for {what}\n{tails}")


@contextlib.contextmanager
def one_node_cluster(root: Path, start_timeout: float = 60):
    """Start munged, slurmctld and slurmd under root, wait for the node to be idle, yield a
    Cluster; kill the three daemons on the way out, whatever happened."""
    root = Path(root).resolve()
    root.mkdir(parents=True, exist_ok=True)
    conf, node = write_config(root)
    key = root / "munge" / "munge.key"
    key.write_bytes(os.urandom(1024))
    key.chmod(0o400)
    # The jobstep plugin (snakemake-executor-plugin-slurm-jobstep 0.6.1) removes every
    # SLURM_* variable but the job's identity before it calls srun inside the job, SLURM_CONF
    # included, so an srun in a job finds no slurm.conf at a path other than
    # /etc/slurm/slurm.conf. This srun, first on PATH (which sbatch --export=ALL passes on),
    # sets it back.
    bindir = root / "bin"
    bindir.mkdir(exist_ok=True)
    wrapper = bindir / "srun"
    wrapper.write_text(f"#!/bin/sh\nSLURM_CONF={conf}\nexport SLURM_CONF\nexec {_exe('srun')} \"$@\"\n")
    wrapper.chmod(0o755)
    env = dict(os.environ, SLURM_CONF=str(conf), PATH=f"{bindir}{os.pathsep}{os.environ.get('PATH', '')}")
    # munged in the foreground logs to its stderr (munged.stdout); --log-file only keeps it
    # off /var/log
    logs = {"munged": root / "log" / "munged.stdout", "slurmctld": root / "log" / "slurmctld.log",
            "slurmd": root / "log" / "slurmd.log"}
    procs: list[subprocess.Popen] = []
    outs = []
    cluster = Cluster(root=root, conf=conf, node=node, env=env, jobcomp=root / "log" / "jobcomp.txt", logs=logs)

    def daemon(*cmd):
        out = open(root / "log" / f"{Path(cmd[0]).name}.stdout", "w")
        outs.append(out)
        procs.append(subprocess.Popen(list(cmd), env=env, stdout=out, stderr=subprocess.STDOUT,
                                      start_new_session=True))

    try:
        m = root / "munge"
        daemon(_exe("munged"), "--foreground", "--force", f"--socket={m}/munge.socket",
               f"--key-file={key}", f"--pid-file={m}/munged.pid", f"--log-file={root / 'log' / 'munged.log'}",
               f"--seed-file={m}/munged.seed")
        _wait(lambda: (m / "munge.socket").exists(), "munged's socket", start_timeout, logs)
        # -D: stay in the foreground (the Popen is the daemon); -i: ignore state left by
        # an earlier cluster in this directory
        daemon(_exe("slurmctld"), "-D", "-i", "-f", str(conf))
        _wait(lambda: subprocess.run([_exe("scontrol"), "ping"], env=env, capture_output=True,
                                     text=True).stdout.find("UP") >= 0, "slurmctld", start_timeout, logs)
        daemon(_exe("slurmd"), "-D", "-f", str(conf))

        def idle():
            r = subprocess.run([_exe("sinfo"), "-h", "-N", "-o", "%N %t"], env=env, capture_output=True, text=True)
            return r.returncode == 0 and r.stdout.split() and all(
                ln.split()[1] == "idle" for ln in r.stdout.strip().splitlines())
        _wait(idle, f"node {node} to be idle in sinfo", start_timeout, logs)
        yield cluster
    finally:
        if len(procs) == 3 and all(p.poll() is None for p in procs):
            # cancel what is left (a failed or killed run) so that no job outlives slurmd
            subprocess.run([_exe("scancel"), "--full", f"--user={getpass.getuser()}"], env=env,
                           capture_output=True, timeout=30)
            with contextlib.suppress(RuntimeError):
                _wait(lambda: not subprocess.run([_exe("squeue"), "-h", "-t", "R,CG,PD"], env=env,
                                                 capture_output=True, text=True).stdout.strip(),
                      "the cancelled jobs to end", 60, {})
        for p in reversed(procs):            # slurmd, slurmctld, munged
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=15)
        for out in outs:
            out.close()


if __name__ == "__main__":
    import sys

    def _stop(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)        # also where a background job ignores SIGINT
    d = Path(sys.argv[1] if len(sys.argv) > 1 else "/tmp/ectlab-slurm")
    with one_node_cluster(d) as c:
        print(f"cluster up: export SLURM_CONF={c.conf} PATH={c.root / 'bin'}:$PATH   "
              "(Ctrl-C or SIGTERM stops it)", flush=True)
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            pass
