"""ectlab.run.job: the rule-script prelude (run in a child process: it rewires fds 1 and 2)."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(tmp_path, body: str, threads: int = 3, env: dict | None = None):
    log = tmp_path / "logs" / "job.log"
    log.parent.mkdir()
    script = tmp_path / "script.py"
    script.write_text(textwrap.dedent(f"""
        import types
        snakemake = types.SimpleNamespace(threads={threads}, log=[{str(log)!r}])
        from ectlab.run.job import job
        smk = job(globals())
        assert smk is snakemake
    """) + textwrap.dedent(body))
    e = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                                          "MKL_NUM_THREADS", "OMP_WAIT_POLICY", "MPLBACKEND")}
    e["PYTHONPATH"] = str(ROOT)
    e.update(env or {})
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=e, timeout=120)
    return proc, log.read_text()


def test_c_level_and_python_output_land_in_the_log(tmp_path):
    proc, log = _run(tmp_path, """
        import os, sys
        print("python stdout")
        print("python stderr", file=sys.stderr)
        sys.stdout.flush()
        os.write(1, b"fd one\\n")
        os.write(2, b"fd two\\n")
        import ctypes
        libc = ctypes.CDLL(None)
        libc.puts(b"libc puts")
        libc.fflush(None)
    """)
    assert proc.returncode == 0, proc.stderr
    for line in ("python stdout", "python stderr", "fd one", "fd two", "libc puts"):
        assert line in log
    assert proc.stdout == "" and proc.stderr == ""      # nothing escaped to the terminal


def test_threads_and_backend_are_set_from_the_rule(tmp_path):
    proc, log = _run(tmp_path, """
        import os
        print({k: os.environ[k] for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                          "OMP_WAIT_POLICY", "MPLBACKEND")})
        import torch
        print("torch threads", torch.get_num_threads())
        import matplotlib
        print("backend", matplotlib.get_backend())
    """, threads=2)
    assert proc.returncode == 0, proc.stderr
    assert ("{'OMP_NUM_THREADS': '2', 'OPENBLAS_NUM_THREADS': '2', 'MKL_NUM_THREADS': '2', "
            "'OMP_WAIT_POLICY': 'PASSIVE', 'MPLBACKEND': 'Agg'}") in log
    assert "torch threads 2" in log
    assert "backend agg" in log.lower()


def test_a_failure_names_itself_on_the_terminal_and_logs_the_traceback(tmp_path):
    proc, log = _run(tmp_path, """
        raise FileNotFoundError("no such demo file: results/demos/spatial/t0.hdf5")
    """)
    assert proc.returncode == 1
    assert "ectlab: no such demo file: results/demos/spatial/t0.hdf5" in proc.stderr
    assert "Traceback" in log and "FileNotFoundError" in log


def test_zero_threads_and_a_missing_snakemake_object_are_errors():
    from ectlab.run.job import job
    with pytest.raises(RuntimeError, match="no `snakemake` object"):
        job({})
    with pytest.raises(ValueError, match="at least one thread"):
        job(type("S", (), {"threads": 0, "log": []})())
