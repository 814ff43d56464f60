"""Code-aware reruns: a digest of the ``ectlab`` source a rule script runs.

Snakemake reruns a ``script:`` rule when the script file changes, not when a library
module it imports does.  Each rule therefore carries ``params: code=script_digest(...)``
(see ``workflow/rules/common.smk``): a hash of every ``ectlab`` module the script can
import, found by following ``import`` statements (module-level and inside functions,
absolute and relative) from the script through the package.  Editing any module in that
closure changes the param, so the job and everything downstream reruns; editing an
unrelated module does not.

Why a module is in a rule's closure::

    python -m ectlab.run.code_digest --explain embed_instructions      # a rule, or a script name / path
    python -m ectlab.run.code_digest --module ectlab.eval.labels        # the rules whose digest it enters

``--explain`` prints the closure and, for every module, the chain of imports that brings it
in (file and line of each import, and whether it sits inside a function).
"""
from __future__ import annotations

import ast
import hashlib
import os
import re
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

PACKAGE = "ectlab"
ROOT = Path(__file__).resolve().parents[1]      # .../ectlab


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
    return {name for name, _, _ in _import_sites(path, module)}


def _import_sites(path: Path, module: str | None) -> frozenset[tuple[str, int, bool]]:
    st = path.stat()
    return _imports_cached(str(path), module, st.st_mtime_ns, st.st_size)


@lru_cache(maxsize=None)
def _imports_cached(path_s: str, module: str | None, _mtime: int, _size: int) -> frozenset[tuple[str, int, bool]]:
    """``(name, line, in_function)`` of every dotted ``ectlab`` name imported anywhere in
    ``path`` (``module``: its own name, for resolving relative imports; None for a script
    outside the package); ``in_function``: the import sits inside a function (a lazy import)."""
    path = Path(path_s)
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_pkg = path.name == "__init__.py"
    out: set[tuple[str, int, bool]] = set()

    def visit(node, lazy: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = lazy or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                out.update((a.name, child.lineno, lazy) for a in child.names if a.name.split(".")[0] == PACKAGE)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    if module is None:
                        continue
                    pkg = module.split(".") if is_pkg else module.split(".")[:-1]
                    pkg = pkg[: len(pkg) - (child.level - 1)]
                    base = ".".join(pkg + ([child.module] if child.module else []))
                else:
                    base = child.module or ""
                if base.split(".")[0] != PACKAGE:
                    continue
                out.add((base, child.lineno, lazy))
                out.update((f"{base}.{a.name}", child.lineno, lazy) for a in child.names)  # may be submodules
            visit(child, inner)

    visit(tree, False)
    return frozenset(out)


@dataclass(frozen=True)
class Reason:
    """How a module entered a closure: ``importer`` (a file) imports ``name`` at ``line``
    (inside a function if ``lazy``); the module is ``name`` itself or, when ``name`` is one
    of its submodules or a name defined in it, the package or module that import runs."""
    importer: Path
    name: str
    line: int
    lazy: bool


def _tree_stamp(root: Path) -> str:
    """A hash of which ``.py`` files exist under ``root``: what resolving a dotted name to a
    file (:func:`_module_file`) depends on, so resolved imports are cached per stamp."""
    names = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d != "__pycache__")
        names.extend(f"{dirpath}/{f}" for f in sorted(filenames) if f.endswith(".py"))
    return hashlib.sha1("\0".join(names).encode()).hexdigest()


@lru_cache(maxsize=None)
def _module_name_cached(path_s: str, root_s: str) -> str:
    return _module_name(Path(path_s), Path(root_s))


@lru_cache(maxsize=None)
def _resolved_sites(path_s: str, module: str | None, root_s: str, _tree: str, _mtime: int, _size: int
                    ) -> tuple[tuple[Path, str, int, bool], ...]:
    """``(file, name, line, lazy)`` for every import site of ``path`` (in line, name order)
    and every ``ectlab`` file it reaches: the module ``name`` and each parent package
    (``_tree``: :func:`_tree_stamp`, ``_mtime``/``_size``: ``path``'s stat, as cache keys)."""
    root = Path(root_s)
    out = []
    for name, line, lazy in sorted(_imports_cached(path_s, module, _mtime, _size), key=lambda x: (x[1], x[0])):
        parts = name.split(".")
        for k in range(1, len(parts) + 1):
            f = _module_file(".".join(parts[:k]), root)
            if f is not None:
                out.append((f, name, line, lazy))
    return tuple(out)


def closure_reasons(script: str | Path, root: Path = ROOT) -> dict[Path, Reason]:
    """Every file of :func:`module_closure` with the import that first reaches it on a
    shortest chain from ``script`` (breadth first; ties broken by file, line and name)."""
    reasons: dict[Path, Reason] = {}
    tree, root_s = _tree_stamp(root), str(root)
    frontier = [(Path(script), None)]
    while frontier:
        nxt = []
        for path, mod in frontier:
            st = path.stat()
            for f, name, line, lazy in _resolved_sites(str(path), mod, root_s, tree, st.st_mtime_ns, st.st_size):
                if f not in reasons:
                    reasons[f] = Reason(path, name, line, lazy)
                    nxt.append((f, _module_name_cached(str(f), root_s)))
        frontier = nxt
    return reasons


def module_closure(script: str | Path, root: Path = ROOT) -> list[Path]:
    """Every ``ectlab`` source file ``script`` can import, sorted (parent packages'
    ``__init__.py`` included, since importing a submodule runs them); ``root`` is the
    package directory (default: this installed package)."""
    return sorted(closure_reasons(script, root))


@lru_cache(maxsize=None)
def _digest_cached(script: str, root: str, stamp: tuple) -> str:
    """``stamp``: ``(file, mtime_ns, size)`` of every file of the script's closure, sorted."""
    h = hashlib.sha256()
    for f_s, _, _ in stamp:
        f = Path(f_s)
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


# ----------------------------------------------------------------------------- rules and explanations
RULE_RE = re.compile(r"^\s*(?:rule|checkpoint)\s*(\w*)\s*:")
SCRIPT_RE = re.compile(r'^\s*"\.\./scripts/([\w.]+\.py)"')
CODE_RE = re.compile(r'\bcode\s*=\s*code\(\s*"([\w.]+\.py)"\s*\)')


@dataclass(frozen=True)
class RuleScript:
    """A rule of ``workflow/rules/*.smk`` with a ``script:``: its name (None for a rule
    defined in a loop, named at parse time), script and ``code(...)`` param (file names
    under ``workflow/scripts/``), and where it is defined."""
    name: str | None
    script: str
    code: str | None
    smk: Path
    line: int


def rule_scripts(workflow: str | Path) -> list[RuleScript]:
    """Every rule with a ``script:`` in ``workflow/rules/*.smk`` (``workflow``: the
    workflow directory holding ``rules/`` and ``scripts/``), in file order.  Reads the
    rule files as text: ``script:`` must be followed by one plain string on the next line
    (``tests/test_workflow.py`` checks that)."""
    out = []
    for smk in sorted((Path(workflow) / "rules").glob("*.smk")):
        lines = smk.read_text(encoding="utf-8").splitlines()
        cur = None                                     # [name, line, code]
        for i, ln in enumerate(lines):
            m = RULE_RE.match(ln)
            if m and not ln.lstrip().startswith(("ruleorder", "rules")):
                cur = [m.group(1) or None, i + 1, None]
                continue
            if cur is None:
                continue
            c = CODE_RE.search(ln)
            if c:
                cur[2] = c.group(1)
            if ln.strip() == "script:" and i + 1 < len(lines):
                sm = SCRIPT_RE.match(lines[i + 1])
                if sm:
                    out.append(RuleScript(cur[0], sm.group(1), cur[2], smk, cur[1]))
                cur = None
    return out


def _workflow_dir(workflow: str | Path | None = None) -> Path:
    for d in ([Path(workflow)] if workflow else [Path.cwd() / "workflow", ROOT.parent / "workflow"]):
        if (d / "rules").is_dir() and (d / "scripts").is_dir():
            return d
    raise FileNotFoundError("no workflow directory (with rules/ and scripts/) found; pass --workflow DIR")


def resolve_script(target: str, workflow: str | Path | None = None) -> tuple[Path, list[str]]:
    """The script of ``target`` -- a path to a file, a script name under
    ``workflow/scripts/`` (``train`` or ``train.py``) or a rule name -- and the rules that
    run it."""
    p = Path(target)
    if p.suffix == ".py" and p.is_file():
        wf = None
        try:
            wf = _workflow_dir(workflow)
        except FileNotFoundError:
            pass
        rules = [r.name or f"<loop in {r.smk.name}>" for r in (rule_scripts(wf) if wf else [])
                 if (wf / "scripts" / r.script).resolve() == p.resolve()]
        return p, rules
    wf = _workflow_dir(workflow)
    rs = rule_scripts(wf)
    by_rule = {r.name: r.script for r in rs if r.name}
    name = target if target.endswith(".py") else f"{target}.py"
    if (wf / "scripts" / name).is_file():
        script = name
    elif target in by_rule:
        script = by_rule[target]
    else:
        raise SystemExit(f"{target!r} is neither a file, a script in {wf / 'scripts'} nor a rule with a script")
    return wf / "scripts" / script, [r.name or f"<loop in {r.smk.name}>" for r in rs if r.script == script]


def import_chain(script: str | Path, module_file: Path, root: Path = ROOT,
                 reasons: dict[Path, Reason] | None = None) -> list[Reason]:
    """The imports, from ``script`` on, that bring ``module_file`` into the closure."""
    reasons = closure_reasons(script, root) if reasons is None else reasons
    chain, f = [], module_file
    while f in reasons:
        r = reasons[f]
        chain.append(r)
        f = r.importer
    return chain[::-1]


def _where(path: Path, root: Path) -> str:
    """A module's dotted name; a file outside the package (a rule script) by its path."""
    try:
        path.resolve().relative_to(root.resolve())
        return _module_name(path, root)
    except ValueError:
        try:
            return str(path.resolve().relative_to(Path.cwd()))
        except ValueError:
            return str(path)


def explain(script: str | Path, root: Path = ROOT) -> str:
    """The closure of ``script``, one module a line, each with the chain of imports that
    brings it in, ``A:12 > B:30 (lazy) > C``: line 12 of A imports B, line 30 of B (inside
    a function) imports C.  ``[package of X]``: C is a package whose ``__init__.py`` runs
    when its submodule X is imported; ``[for X]``: the import names X, defined in C."""
    reasons = closure_reasons(script, root)
    lines = []
    for f in sorted(reasons, key=lambda f: _module_name(f, root)):
        mod = _module_name(f, root)
        hops = [f"{_where(r.importer, root)}:{r.line}{' (lazy)' if r.lazy else ''}"
                for r in import_chain(script, f, root, reasons)]
        last = reasons[f]
        what = ""
        if last.name != mod:
            sub = _module_file(last.name, root) is not None
            what = f"  [package of {last.name}]" if sub else f"  [for {last.name}]"
        lines.append(f"{mod:<40} {' > '.join(hops + [mod])}{what}")
    return "\n".join(lines)


def module_rules(workflow: str | Path, root: Path = ROOT) -> dict[str, set[str]]:
    """{module name: the rules whose code digest it enters} over every rule of the
    workflow (a rule defined in a loop is named ``<script>``)."""
    wf = Path(workflow)
    out: dict[str, set[str]] = {}
    for r in rule_scripts(wf):
        for f in module_closure(wf / "scripts" / r.script, root):
            out.setdefault(_module_name(f, root), set()).add(r.name or f"<{r.script}>")
    return out


def main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="python -m ectlab.run.code_digest",
                                 description="The ectlab modules a rule script's code digest covers, and why.")
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--explain", metavar="SCRIPT_OR_RULE",
                   help="a rule name, a script name under workflow/scripts/ or a path to a script")
    g.add_argument("--module", metavar="MODULE", help="a dotted ectlab module: the rules whose digest it enters")
    ap.add_argument("--workflow", metavar="DIR", help="the workflow directory (default: ./workflow, then the "
                                                       "one beside the package)")
    a = ap.parse_args(argv)
    if a.module:
        rules = module_rules(_workflow_dir(a.workflow)).get(a.module, set())
        print(f"{a.module}: in the code digest of {len(rules)} rule(s)")
        for r in sorted(rules):
            print(f"  {r}")
        return 0
    script, rules = resolve_script(a.explain, a.workflow)
    n = len(module_closure(script))
    print(f"{_where(Path(script), ROOT)}: {n} ectlab modules, digest {script_digest(script)}"
          + (f"; rules: {', '.join(rules)}" if rules else ""))
    print(explain(script))
    return 0


if __name__ == "__main__":
    sys.exit(main())
