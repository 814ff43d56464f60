"""What a result was made with: the installed environment as a lock, and its hash.

The README's set-up installs exact versions from ``constraints.txt`` (pip constraints,
updated on purpose).  Every model (``versions.json``) and the tables
(``results/tables/provenance.json``) record

* ``environment_sha256``: SHA-256 of the sorted ``name==version`` lines of every
  distribution installed in the running interpreter (ectlab itself excluded), i.e. the
  lock actually in effect -- two results with the same hash were made with the same
  package versions;
* ``constraints_sha256``: SHA-256 of the ``constraints.txt`` next to the workflow (None
  when run outside a checkout), and ``constraints_match``: whether every pin in it equals
  the installed version (for installed packages).

What is bit-identical: the same config, the same lock and the same machine give
byte-identical demos, checkpoints, records and tables (tested by the end-to-end run).
Across machines (another CPU, another BLAS code path) floating-point results of training
can differ in the last bits and then diverge; across locks anything may differ.
"""
from __future__ import annotations

import hashlib
import re
from importlib import metadata
from pathlib import Path

EXCLUDE = {"ectlab"}


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def installed_packages() -> dict[str, str]:
    """{normalised distribution name: version} of the running environment, sorted."""
    out: dict[str, str] = {}
    for d in metadata.distributions():
        name = d.metadata.get("Name")
        if name and _norm(name) not in EXCLUDE:
            out[_norm(name)] = d.version
    return dict(sorted(out.items()))


def environment_sha256(packages: dict[str, str] | None = None) -> str:
    pk = installed_packages() if packages is None else packages
    text = "".join(f"{k}=={v}\n" for k, v in sorted(pk.items()))
    return hashlib.sha256(text.encode()).hexdigest()


def read_constraints(path: str | Path) -> dict[str, str]:
    """{normalised name: version} of a pip constraints file's ``name==version`` lines
    (comments, blank lines and local version labels after ``+`` kept as written)."""
    pins: dict[str, str] = {}
    for raw in Path(path).read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if "==" not in line:
            raise ValueError(f"{path}: not a 'name==version' pin: {raw!r}")
        name, version = line.split("==", 1)
        pins[_norm(name.split("[", 1)[0].strip())] = version.strip()
    return pins


def constraints_mismatch(pins: dict[str, str], packages: dict[str, str]) -> dict[str, tuple[str, str | None]]:
    """{name: (pinned, installed)} of every installed package whose version differs from
    its pin (as with pip constraints, a pin of a package that is not installed is met)."""
    return {k: (v, packages[k]) for k, v in pins.items() if k in packages and packages[k] != v}


def provenance(constraints: str | Path | None = None) -> dict:
    """The lock record written beside models and tables (no timestamps, no paths)."""
    pk = installed_packages()
    rec = {"environment_sha256": environment_sha256(pk), "constraints_sha256": None, "constraints_match": None,
           "constraints_mismatch": {}}
    if constraints is not None and Path(constraints).is_file():
        rec["constraints_sha256"] = hashlib.sha256(Path(constraints).read_bytes()).hexdigest()
        bad = constraints_mismatch(read_constraints(constraints), pk)
        rec["constraints_match"] = not bad
        rec["constraints_mismatch"] = {k: list(v) for k, v in sorted(bad.items())}
    return rec


def repo_constraints() -> Path | None:
    """``constraints.txt`` of the checkout this package is imported from, if any."""
    p = Path(__file__).resolve().parents[2] / "constraints.txt"
    return p if p.is_file() else None
