"""Evaluation records: one row per episode (:data:`RECORD_FIELDS`), as a DataFrame and
parquet files."""
from __future__ import annotations

import os
from pathlib import Path

from ...io.atomic import atomic_path

MODEL_FIELDS = ("arch", "method", "scale", "seed")
RECORD_FIELDS = MODEL_FIELDS + (
    "suite", "task", "cell", "counterfactual", "episode", "episode_seed", "instruction", "cell_instruction",
    "source_instruction", "rule", "goals", "success", "goal_status", "source_success", "steps", "policy_steps",
    "settle_steps", "n_exec", "first_success_step", "first_source_success_step", "final_ee_pos", "traj",
    "traj_every", "objects_traj", "first_close_step", "first_close_object", "first_close_dist", "n_policy_calls",
    "first_grasp_step", "first_grasp_object", "first_pull_step", "first_pull_fixture", "final_places", "scene_json")


def records_frame(records: list[dict]):
    """Records -> DataFrame with the columns in RECORD_FIELDS order (extra model keys appended)."""
    import pandas as pd
    rows = [{k: v for k, v in r.items() if not k.startswith("_")} for r in records]
    df = pd.DataFrame(rows)
    cols = [c for c in RECORD_FIELDS if c in df.columns] + [c for c in df.columns if c not in RECORD_FIELDS]
    df = df[cols]
    for c in ("first_success_step", "first_source_success_step", "first_close_step"):
        if c in df.columns:
            df[c] = df[c].astype("Int64")
    return df


def write_records(records: list[dict], path: str | os.PathLike) -> Path:
    """Write records to a parquet file (atomically)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        records_frame(records).to_parquet(tmp, engine="pyarrow", index=False)
    return path


def read_records(path: str | os.PathLike):
    import pandas as pd
    return pd.read_parquet(path, engine="pyarrow")
