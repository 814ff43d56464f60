"""The LeRobot v3.0 layout the export writes: file path templates, LeRobot's default
chunk and file sizes, the feature keys (cameras, state and action names) and
:class:`ExportError`.  The layout itself is described in :mod:`ectlab.export.lerobot`."""
from __future__ import annotations

from ..data.demos import IMAGE_KEYS, OBS_KEYS
from ..sim.robot import JOINT_NAMES

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000                # LeRobot's defaults
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
TASKS_PATH = "meta/tasks.parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
ROBOT_TYPE = "ectlab_ur5e_like"   # the 6-DoF UR5e-like arm with a parallel-jaw gripper (ectlab.sim.robot)
DEFAULT_REPO_ID = "ectlab/default"
VIDEO_CODEC = "h264"

# LeRobot feature key -> ectlab obs key
CAMERAS = {"observation.images.agentview": "agentview_rgb", "observation.images.wrist": "eye_in_hand_rgb"}
STATE_KEYS = tuple(k for k in OBS_KEYS if k not in IMAGE_KEYS)   # ee_pos, ee_quat, gripper_qpos, joint_pos
STATE_NAMES = {
    "ee_pos": ["ee_pos.x", "ee_pos.y", "ee_pos.z"],
    "ee_quat": ["ee_quat.w", "ee_quat.x", "ee_quat.y", "ee_quat.z"],    # MuJoCo order
    "gripper_qpos": ["gripper_qpos.opening"],
    "joint_pos": [f"joint_pos.{n}" for n in JOINT_NAMES],
}
ACTION_NAMES = ["delta_ee_pos.x", "delta_ee_pos.y", "delta_ee_pos.z",
                "delta_ee_rot.x", "delta_ee_rot.y", "delta_ee_rot.z", "gripper"]
STATE_DIM = sum(len(STATE_NAMES[k]) for k in STATE_KEYS)
ACTION_DIM = len(ACTION_NAMES)
FRAME_INT_FEATURES = ("frame_index", "episode_index", "index", "task_index")

assert set(CAMERAS.values()) == set(IMAGE_KEYS) and set(STATE_KEYS) == set(STATE_NAMES)


class ExportError(RuntimeError):
    """Bad export input (pair index, links, shapes, options); the message names the file."""
