"""Configuration schema: shipped configs validate, malformed ones are rejected
with a message that names the offending key, and defaults are filled."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from ectlab.config import ConfigError, load_config, load_schema, validate_config

REPO = Path(__file__).resolve().parents[1]
CONFIGS = ["config.yaml", "smoke.yaml", "paper.yaml"]


@pytest.fixture
def default_cfg() -> dict:
    return load_config(REPO / "config" / "config.yaml")


@pytest.mark.parametrize("name", CONFIGS)
def test_shipped_configs_validate(name):
    cfg = load_config(REPO / "config" / name)
    assert set(cfg["suites"]) <= {"spatial", "object", "goal", "long"}
    if name != "config.yaml":           # the default runs two suites (sized for 2 CPU cores)
        assert set(cfg["suites"]) == {"spatial", "object", "goal", "long"}


def test_default_values(default_cfg):
    assert default_cfg["suites"] == ["spatial", "goal"]
    assert default_cfg["tasks_per_suite"] == {"spatial": 2, "goal": 5}
    assert default_cfg["demos"]["n_per_task"] == 24
    assert default_cfg["training"]["heldout_per_task"] == 4
    assert default_cfg["sim"]["image_size"] == 64


def test_smoke_and_paper_values():
    smoke = load_config(REPO / "config" / "smoke.yaml")
    assert smoke["tasks_per_suite"] == 1
    assert smoke["demos"]["n_per_task"] == 3
    assert smoke["sim"]["image_size"] == 32
    paper = load_config(REPO / "config" / "paper.yaml")
    assert paper["demos"]["n_per_task"] == 54
    assert paper["training"]["demos_per_task"] == 50
    assert paper["sim"]["image_size"] == 128


def test_shipped_default_config_matches_schema_defaults(default_cfg):
    """config/config.yaml spells out exactly the schema defaults."""
    assert default_cfg == validate_config({})


def test_defaults_filled():
    cfg = validate_config({"demos": {"n_per_task": 7}})
    assert cfg["demos"]["n_per_task"] == 7
    assert cfg["demos"]["max_attempts_factor"] == 3
    assert cfg["demos"]["layout_noise"] == 0.02
    assert cfg["demos"]["waypoint_noise"] == 0.005
    assert cfg["sim"] == {"image_size": 64, "control_hz": 20, "physics_dt": 0.002}
    assert cfg["resources"] == {"demo_threads": 1, "counterpart_threads": 1}
    assert cfg["training"]["steps"] == 5000 and cfg["counterparts"]["center"] == [0.0, 0.0]
    assert cfg["seed"] == 0
    assert cfg["suites"] == ["spatial", "goal"]
    assert cfg["tasks_per_suite"] == {"spatial": 2, "goal": 5}


def test_validate_does_not_mutate_input():
    raw = {"demos": {"n_per_task": 7}}
    before = copy.deepcopy(raw)
    validate_config(raw)
    assert raw == before


def test_defaults_are_not_shared_between_calls():
    a = validate_config({})
    a["suites"].append("long")
    assert validate_config({})["suites"] == ["spatial", "goal"]


def test_every_object_forbids_unknown_keys():
    def walk(schema, where):
        if schema.get("type") == "object":
            assert schema.get("additionalProperties") is False, where
        for name, sub in schema.get("properties", {}).items():
            walk(sub, f"{where}.{name}")

    walk(load_schema(), "<root>")


def _set(cfg: dict, dotted: str, value) -> dict:
    cfg = copy.deepcopy(cfg)
    *parents, leaf = dotted.split(".")
    node = cfg
    for p in parents:
        node = node.setdefault(p, {})
    node[leaf] = value
    return cfg


@pytest.mark.parametrize(
    "key, value, expected",
    [
        # wrong type
        ("tasks_per_suite", "ten", "config key 'tasks_per_suite': 'ten' is not of type 'integer' or 'object'"),
        ("tasks_per_suite", {"goal": 11}, "config key 'tasks_per_suite.goal': 11 is greater than the maximum of 10"),
        ("tasks_per_suite", {"gaol": 2}, "config key 'tasks_per_suite.gaol': unknown key"),
        ("seed", 1.5, "config key 'seed'"),
        ("sim.image_size", True, "config key 'sim.image_size'"),
        ("sim.physics_dt", "2e-3", "config key 'sim.physics_dt'"),
        ("demos", [1, 2], "config key 'demos'"),
        ("suites", "spatial", "config key 'suites'"),
        # out of range
        ("demos.n_per_task", -3, "config key 'demos.n_per_task': -3 is less than the minimum of 1"),
        ("tasks_per_suite", 11, "config key 'tasks_per_suite': 11 is greater than the maximum of 10"),
        ("tasks_per_suite", 0, "config key 'tasks_per_suite'"),
        ("sim.image_size", 8, "config key 'sim.image_size'"),
        ("sim.image_size", 512, "config key 'sim.image_size'"),
        ("demos.layout_noise", 0.5, "config key 'demos.layout_noise'"),
        ("demos.waypoint_noise", -0.1, "config key 'demos.waypoint_noise'"),
        ("demos.max_attempts_factor", 0, "config key 'demos.max_attempts_factor'"),
        ("resources.demo_threads", 0, "config key 'resources.demo_threads'"),
        ("sim.physics_dt", 0, "config key 'sim.physics_dt'"),
        ("seed", -1, "config key 'seed'"),
        # bad suite names / list shape
        ("suites", ["spatial", "spatail"], "config key 'suites[1]': 'spatail' is not one of"),
        ("suites", [], "config key 'suites'"),
        ("suites", ["goal", "goal"], "config key 'suites'"),
        # unknown keys (typos)
        ("demos.n_per_tsak", 3, "config key 'demos.n_per_tsak': unknown key"),
        ("sim.fps", 30, "config key 'sim.fps': unknown key"),
        ("resources.gpus", 1, "config key 'resources.gpus': unknown key"),
        ("trainng", {}, "config key 'trainng': unknown key"),
        ("training.grid", [{"arch": "prefix", "method": "ect", "scale": 100, "seeds": [0]}],
         "config key 'training.grid[0].method'"),
        ("counterparts.transforms.spatial", [{"name": "m", "mirror": "z"}],
         "config key 'counterparts.transforms.spatial[0].mirror'"),
        # cross-field: control period must be a whole number of physics steps
        ("sim.physics_dt", 0.003, "config key 'sim.physics_dt'"),
    ],
)
def test_malformed_config_rejected(default_cfg, key, value, expected):
    bad = _set(default_cfg, key, value)
    with pytest.raises(ConfigError) as excinfo:
        validate_config(bad)
    assert expected in str(excinfo.value)


def test_config_error_is_value_error():
    assert issubclass(ConfigError, ValueError)


def test_all_problems_reported():
    with pytest.raises(ConfigError) as excinfo:
        validate_config({"seed": "x", "demos": {"n_per_task": 0}, "typo": 1})
    msg = str(excinfo.value)
    for key in ("'seed'", "'demos.n_per_task'", "'typo'"):
        assert key in msg


def test_non_mapping_rejected():
    with pytest.raises(ConfigError):
        validate_config([1, 2, 3])


def test_load_config_errors_name_file_and_key(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("demos:\n  n_per_task: -3\n")
    with pytest.raises(ConfigError) as excinfo:
        load_config(path)
    msg = str(excinfo.value)
    assert str(path) in msg
    assert "config key 'demos.n_per_task': -3 is less than the minimum of 1" in msg

    with pytest.raises(ConfigError, match="not valid YAML"):
        (tmp_path / "broken.yaml").write_text("seed: [unclosed\n")
        load_config(tmp_path / "broken.yaml")
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")


def test_empty_file_gives_defaults(tmp_path):
    path = tmp_path / "empty.yaml"
    path.write_text("# nothing\n")
    assert load_config(path) == validate_config({})


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "ectlab.config", *args],
        capture_output=True, text=True, cwd=REPO,
    )


def test_cli_check_ok():
    res = _cli("check", "config/config.yaml", "config/smoke.yaml", "config/paper.yaml")
    assert res.returncode == 0, res.stderr
    assert "OK config/smoke.yaml" in res.stdout
    # the resolved config is printed as YAML
    assert "n_per_task: 2" in res.stdout


def test_cli_check_bad(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"demos": {"n_per_task": -3}}))
    res = _cli("check", str(bad))
    assert res.returncode == 1
    assert "config key 'demos.n_per_task'" in res.stderr


def test_too_few_demos_for_the_heldout_split_is_rejected():
    with pytest.raises(ConfigError, match="demos.n_per_task.*heldout_per_task"):
        validate_config({"demos": {"n_per_task": 4}, "training": {"heldout_per_task": 4}})
    cfg = validate_config({"demos": {"n_per_task": 5}, "training": {"demos_per_task": None, "heldout_per_task": 4}})
    assert cfg["training"]["heldout_per_task"] == 4


def test_recipe_keys_are_validated():
    with pytest.raises(ConfigError, match="recipe"):
        validate_config({"training": {"recipe": {"policy": {"proprio_features": ["velocity"]}}}})
    with pytest.raises(ConfigError, match="recipe"):
        validate_config({"training": {"recipe": {"train": {"mode": "ect_loss"}}}})
    cfg = validate_config({"training": {"recipe": {"policy": {"proprio_features": ["gripper_qpos"]},
                                                   "train": {"wrist_dropout": 0.5}}}})
    assert cfg["training"]["recipe"]["train"]["wrist_dropout"] == 0.5


def test_per_suite_task_counts_name_every_suite():
    from ectlab.config import n_tasks
    cfg = validate_config({"suites": ["spatial", "goal"], "tasks_per_suite": {"spatial": 3, "goal": 7}})
    assert (n_tasks(cfg, "spatial"), n_tasks(cfg, "goal")) == (3, 7)
    assert n_tasks(validate_config({"tasks_per_suite": 4}), "goal") == 4
    with pytest.raises(ConfigError, match=r"config key 'tasks_per_suite': no count for suite\(s\) object"):
        validate_config({"suites": ["spatial", "object"], "tasks_per_suite": {"spatial": 2}})


def test_n_exec_cannot_exceed_the_chunk_length():
    with pytest.raises(ConfigError, match=r"config key 'eval.n_exec': 20 actions executed per chunk exceed "
                                          r"the chunk length training.horizon=16"):
        validate_config({"eval": {"n_exec": 20}})
    assert validate_config({"eval": {"n_exec": 16}})["eval"]["n_exec"] == 16


def test_non_finite_numbers_are_rejected_by_key():
    # the schema's bounds never reject NaN (every comparison with it is false)
    nan = float("nan")
    with pytest.raises(ConfigError, match=r"config key 'demos.layout_noise': nan is not a finite number"):
        validate_config({"demos": {"layout_noise": nan}})
    with pytest.raises(ConfigError, match=r"config key 'eval.posgen.distances_cm\[1\]': nan is not a finite number"):
        validate_config({"eval": {"posgen": {"distances_cm": [0, nan]}}})
    # a key without bounds (the policy recipe's guidance weight has a minimum only)
    with pytest.raises(ConfigError, match=r"config key 'training.recipe.policy.guidance_weight': inf is not a finite"):
        validate_config({"training": {"recipe": {"policy": {"guidance_weight": float("inf")}}}})
    for v in (float("inf"), float("-inf")):   # bounded keys: the schema's range names the key
        with pytest.raises(ConfigError, match=r"config key 'demos.layout_noise'"):
            validate_config({"demos": {"layout_noise": v}})


def test_nan_from_yaml_is_rejected_by_the_cli(tmp_path, capsys):
    from ectlab.config import main
    p = tmp_path / "nan.yaml"
    p.write_text("demos:\n  layout_noise: .nan\n")
    assert main(["check", "-q", str(p)]) == 1
    assert "config key 'demos.layout_noise': nan is not a finite number" in capsys.readouterr().err


def test_an_external_factory_that_cannot_be_imported_is_rejected_before_any_job():
    with pytest.raises(ConfigError, match=r"config key 'external_policies\[1\]\.factory': module 'no.such.module'"):
        validate_config({"external_policies": [
            {"name": "oracle", "factory": "ectlab.eval.external:oracle_policy"},
            {"name": "bad", "factory": "no.such.module:fn"}]})
    with pytest.raises(ConfigError, match=r"module 'ectlab.no_such_module'"):
        validate_config({"external_policies": [{"name": "bad", "factory": "ectlab.no_such_module:fn"}]})
    cfg = validate_config({"external_policies": [{"name": "oracle", "factory": "ectlab.eval.external:oracle_policy"}]})
    assert cfg["external_policies"][0]["factory"] == "ectlab.eval.external:oracle_policy"
