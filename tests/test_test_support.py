"""The test suite's own guard: without snakemake the workflow tests skip on a workstation
and fail under CI (tests/conftest.py), so a CI run with the wrong interpreter cannot pass
with every workflow and fault test gone."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent


def _pytest(module: str, test: str, **env):
    e = {k: v for k, v in os.environ.items() if k not in ("CI", "ECTLAB_SNAKEMAKE")}
    e.update(env)
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rs",
                           str(TESTS / module), "-k", test], cwd=TESTS.parent, env=e, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.parametrize("module, test", [("test_workflow.py", "test_dry_run_single_target"),
                                          ("test_end_to_end.py", "test_second_dry_run_has_nothing_to_do")])
def test_missing_snakemake_fails_under_ci(module, test, tmp_path):
    missing = str(tmp_path / "no" / "snakemake")
    res = _pytest(module, test, CI="true", ECTLAB_SNAKEMAKE=missing)
    out = res.stdout + res.stderr
    assert res.returncode == 1, out
    assert "1 error" in out and "under CI that is a failure, not a skip" in out and missing in out, out


def test_missing_snakemake_skips_outside_ci(tmp_path):
    missing = str(tmp_path / "no" / "snakemake")
    res = _pytest("test_workflow.py", "test_dry_run_single_target", CI="false", ECTLAB_SNAKEMAKE=missing)
    out = res.stdout + res.stderr
    assert res.returncode == 0 and "1 skipped" in out and "is not an executable file" in out, out
