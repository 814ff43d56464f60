"""Code-aware reruns: a digest of the ``ectlab`` source a rule script runs.

Snakemake reruns a ``script:`` rule when the script file changes, not when a library
module it imports does.  Each rule therefore carries ``params: code=script_digest(...)``
(see ``workflow/rules/common.smk``): a hash of every ``ectlab`` module the script can
import, found by following ``import`` statements (module-level and inside functions,
absolute and relative) from the script through the package.  Editing any module in that
closure changes the param, so the job and everything downstream reruns; editing an
unrelated module does not.
"""
from __future__ import annotations

import ast
import hashlib
from functools import lru_cache
from pathlib import Path

PACKAGE = "ectlab"
ROOT = Path(__file__).resolve().parent          # .../ectlab


def _module_file(name: str, root: Path = ROOT) -> Path | None:
    """The source file of a dotted ``ectlab`` module name (package -> its __init__.py)."""
    parts = name.split(".")
    if parts[0] != PACKAGE:
        return None
    base = root.joinpath(*parts[1:])
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    f = base.with_suffix(".py")
    return f if f.is_file() else None


def _module_name(path: Path, root: Path = ROOT) -> str:
    rel = path.resolve().relative_to(root.resolve().parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path, module: str | None) -> set[str]:
    st = path.stat()
    return _imports_cached(str(path), module, st.st_mtime_ns, st.st_size)


@lru_cache(maxsize=None)
def _imports_cached(path_s: str, module: str | None, _mtime: int, _size: int) -> frozenset[str]:
    """Dotted ``ectlab`` names imported anywhere in ``path`` (``module``: its own name,
    for resolving relative imports; None for a script outside the package)."""
    path = Path(path_s)
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == PACKAGE)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                if module is None:
                    continue
                pkg = module.split(".") if is_pkg else module.split(".")[:-1]
                pkg = pkg[: len(pkg) - (node.level - 1)]
                base = ".".join(pkg + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            if base.split(".")[0] != PACKAGE:
                continue
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)      # may be submodules
    return frozenset(out)


def module_closure(script: str | Path, root: Path = ROOT) -> list[Path]:
    """Every ``ectlab`` source file ``script`` can import, sorted (parent packages'
    ``__init__.py`` included, since importing a submodule runs them); ``root`` is the
    package directory (default: this installed package)."""
    seen: set[Path] = set()
    todo = [(Path(script), None)]
    while todo:
        path, mod = todo.pop()
        for name in _imports(path, mod):
            parts = name.split(".")
            for k in range(1, len(parts) + 1):
                f = _module_file(".".join(parts[:k]), root)
                if f is not None and f not in seen:
                    seen.add(f)
                    todo.append((f, _module_name(f, root)))
    return sorted(seen)


@lru_cache(maxsize=None)
def _digest_cached(script: str, root: str, stamp: tuple) -> str:
    h = hashlib.sha256()
    for f in module_closure(script, Path(root)):
        h.update(str(f.relative_to(Path(root).parent)).encode())
        h.update(b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def script_digest(script: str | Path, root: Path = ROOT) -> str:
    """16 hex digits of SHA-256 over the paths (relative to the package's parent) and
    contents of :func:`module_closure`."""
    p = Path(script).resolve()
    files = module_closure(p, root)
    return _digest_cached(str(p), str(root), tuple((str(f), f.stat().st_mtime_ns, f.stat().st_size) for f in files))
