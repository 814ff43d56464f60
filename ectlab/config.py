"""Loading and validating the pipeline configuration.

The configuration is checked against the JSON schema shipped in
``ectlab/schemas/config.schema.json`` (Draft 2020-12).  Every object in the
schema forbids unknown keys, so a typo such as ``n_per_tsak`` is an error
rather than a silently ignored setting.  Missing keys are filled with the
schema's defaults.

Command line::

    python -m ectlab.config check config/config.yaml [more.yaml ...]
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any, Iterable

import jsonschema
import yaml

__all__ = ["ConfigError", "load_config", "validate_config", "load_schema"]


class ConfigError(ValueError):
    """The configuration is malformed; the message names the offending key."""


@lru_cache(maxsize=1)
def _schema_text() -> str:
    return (resources.files("ectlab") / "schemas" / "config.schema.json").read_text(
        encoding="utf-8"
    )


def load_schema() -> dict:
    """Return (a fresh copy of) the configuration JSON schema."""
    return json.loads(_schema_text())


def _key_path(parts: Iterable[Any]) -> str:
    """Format a JSON path as ``demos.n_per_task`` / ``suites[1]``."""
    out = ""
    for part in parts:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "<root>"


def _fill_defaults(instance: Any, schema: dict) -> None:
    """Insert schema defaults for missing object properties, recursively.

    Only objects are descended into; defaults of nested objects (``{}``) are
    inserted first and then filled themselves.  Values of the wrong type are
    left alone for the validator to report.
    """
    if not isinstance(instance, dict):
        return
    for name, sub in schema.get("properties", {}).items():
        if name not in instance and "default" in sub:
            instance[name] = copy.deepcopy(sub["default"])
        if name in instance:
            _fill_defaults(instance[name], sub)


def _format_error(err: jsonschema.ValidationError) -> str:
    path = list(err.absolute_path)
    if err.validator == "anyOf" and err.context:
        # report the alternative whose type the value has (its range or key error);
        # if it has none of the allowed types, name them all
        typed = [e for e in err.context if e.validator != "type"]
        if typed:
            return _format_error(jsonschema.exceptions.best_match(typed))
        types = " or ".join(repr(e.validator_value) for e in err.context)
        return f"config key {_key_path(path)!r}: {err.instance!r} is not of type {types}"
    if err.validator == "additionalProperties" and isinstance(err.instance, dict):
        allowed = sorted(err.schema.get("properties", {}))
        unknown = sorted(set(err.instance) - set(allowed))
        return "; ".join(
            f"config key {_key_path(path + [k])!r}: unknown key "
            f"(allowed here: {', '.join(allowed)})"
            for k in unknown
        )
    return f"config key {_key_path(path)!r}: {err.message}"


def n_tasks(cfg: dict, suite: str) -> int:
    """How many tasks (the first N of the suite) a run uses for ``suite``:
    ``tasks_per_suite`` if it is one count, else its entry for ``suite``."""
    n = cfg["tasks_per_suite"]
    if isinstance(n, dict):
        if suite not in n:
            raise ConfigError(f"config key 'tasks_per_suite': no count for suite {suite!r} (has: {', '.join(n)})")
        return int(n[suite])
    return int(n)


def _nonfinite_keys(value, path: list) -> list[str]:
    """Keys whose value is a NaN or infinite number (JSON schema's bounds pass NaN: every
    comparison with it is false), anywhere in the config, lists included."""
    if isinstance(value, float) and not math.isfinite(value):
        return [f"config key {_key_path(path)!r}: {value!r} is not a finite number"]
    if isinstance(value, dict):
        return [p for k, v in value.items() for p in _nonfinite_keys(v, path + [k])]
    if isinstance(value, list):
        return [p for i, v in enumerate(value) for p in _nonfinite_keys(v, path + [i])]
    return []


def _factory_problems(cfg: dict) -> list[str]:
    """``external_policies`` factories whose module cannot be found, caught before any job
    starts rather than inside ``evaluate_external``.  Only the module is located
    (``importlib.util.find_spec``: parent packages are imported, the module itself is not
    run); a missing attribute is still reported by the job, by path and name."""
    import importlib.util

    problems = []
    for i, pol in enumerate(cfg.get("external_policies") or []):
        spec = pol.get("factory")
        if not spec:
            continue
        mod_name = spec.split(":", 1)[0]
        try:
            found = importlib.util.find_spec(mod_name) is not None
        except (ImportError, ValueError) as exc:  # a parent package is missing or broken
            found, why = False, f": {exc}"
        else:
            why = ""
        if not found:
            problems.append(
                f"config key 'external_policies[{i}].factory': module {mod_name!r} of {spec!r} "
                f"cannot be imported{why or ' (not found on the Python path)'}"
            )
    return problems


def _semantic_checks(cfg: dict) -> list[str]:
    """Cross-field constraints that JSON schema cannot express."""
    problems = _nonfinite_keys(cfg, []) + _factory_problems(cfg)
    sim = cfg["sim"]
    substeps = 1.0 / (sim["control_hz"] * sim["physics_dt"])
    if substeps < 1 or not math.isclose(substeps, round(substeps), rel_tol=0, abs_tol=1e-6):
        problems.append(
            f"config key 'sim.physics_dt': {sim['physics_dt']} does not divide the "
            f"control period 1/{sim['control_hz']} s into a whole number of physics steps"
        )
    per_suite = cfg["tasks_per_suite"]
    if isinstance(per_suite, dict):
        missing = [s for s in cfg["suites"] if s not in per_suite]
        if missing:
            problems.append(
                f"config key 'tasks_per_suite': no count for suite(s) {', '.join(missing)} "
                f"(give one count for all suites, or one per configured suite)"
            )
    tr = cfg["training"]
    if cfg["eval"]["n_exec"] > tr["horizon"]:
        problems.append(
            f"config key 'eval.n_exec': {cfg['eval']['n_exec']} actions executed per chunk exceed the "
            f"chunk length training.horizon={tr['horizon']}"
        )
    if cfg["demos"]["n_per_task"] <= int(tr["heldout_per_task"]):
        problems.append(
            f"config key 'demos.n_per_task': {cfg['demos']['n_per_task']} demos leave none to train on "
            f"after training.heldout_per_task={tr['heldout_per_task']} are held out"
        )
    mech = cfg["mech"]
    if mech["injection_rollouts"] > mech["episodes_per_task"]:
        problems.append(
            f"config key 'mech.injection_rollouts': {mech['injection_rollouts']} rollouts per pair need as many "
            f"stored id episodes per task, but mech.episodes_per_task={mech['episodes_per_task']}"
        )
    rl = cfg["rl"]
    n_exec = rl["n_exec"] if rl["n_exec"] is not None else cfg["eval"]["n_exec"]
    if n_exec > tr["horizon"]:
        problems.append(
            f"config key 'rl.n_exec': {n_exec} actions executed per chunk exceed the chunk length "
            f"training.horizon={tr['horizon']}"
        )
    if not rl["noise_min"] <= rl["noise_scale"] <= rl["noise_max"]:
        problems.append(
            f"config key 'rl.noise_scale': {rl['noise_scale']} must lie in [rl.noise_min, rl.noise_max] = "
            f"[{rl['noise_min']}, {rl['noise_max']}]"
        )
    return problems


def rl_arm_problems(cfg: dict) -> list[str]:
    """The ``rl.arms`` that are not models of ``training.grid`` (RL post-trains grid models).
    Checked when RL jobs are planned (workflow/rules/rl.smk), not by :func:`validate_config`,
    so that a grid without those models still runs every other target."""
    rl, tr = cfg["rl"], cfg["training"]
    grid = {(g["arch"], g["method"], int(g["scale"]), int(s)) for g in tr["grid"] for s in g["seeds"]}
    missing = [f"{a['arch']}/{a['method']}/s{rl['scale']}/seed{s}" for a in rl["arms"] for s in a["seeds"]
               if (a["arch"], a["method"], int(rl["scale"]), int(s)) not in grid]
    if missing:
        return [f"config key 'rl.arms': {', '.join(missing)} not in training.grid (RL post-trains models of the grid)"]
    return []


def validate_config(cfg: dict) -> dict:
    """Validate ``cfg`` and return a new dict with defaults filled in.

    Raises :class:`ConfigError` listing every problem, one per line, each of
    the form ``config key 'demos.n_per_task': -3 is less than the minimum of 1``.
    The input mapping is not modified.
    """
    if not isinstance(cfg, dict):
        raise ConfigError(f"config must be a mapping, got {type(cfg).__name__}")
    schema = load_schema()
    out = copy.deepcopy(cfg)
    _fill_defaults(out, schema)
    validator_cls = jsonschema.validators.validator_for(schema)
    validator_cls.check_schema(schema)
    validator = validator_cls(schema)
    errors = sorted(
        validator.iter_errors(out), key=lambda e: (list(map(str, e.absolute_path)), e.message)
    )
    if errors:
        raise ConfigError("\n".join(_format_error(e) for e in errors))
    problems = _semantic_checks(out)
    if problems:
        raise ConfigError("\n".join(problems))
    return out


def load_config(path: str | Path) -> dict:
    """Read a YAML config file, validate it and return it with defaults filled."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read config file {str(path)!r}: {exc}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {str(path)!r} is not valid YAML: {exc}") from exc
    if raw is None:
        raw = {}
    try:
        return validate_config(raw)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ectlab.config", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    check = sub.add_parser("check", help="validate config files and print the resolved config")
    check.add_argument("paths", nargs="+", type=Path, help="YAML config file(s)")
    check.add_argument("-q", "--quiet", action="store_true", help="do not print the resolved config")
    args = parser.parse_args(argv)

    status = 0
    for path in args.paths:
        try:
            cfg = load_config(path)
        except ConfigError as exc:
            print(f"INVALID {exc}", file=sys.stderr)
            status = 1
            continue
        print(f"OK {path}")
        if not args.quiet:
            print(yaml.safe_dump(cfg, sort_keys=False), end="")
    return status


if __name__ == "__main__":
    sys.exit(main())
