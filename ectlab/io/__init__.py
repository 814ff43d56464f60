"""The I/O layer: every read of a demo, counterpart or evaluation-episode file goes through
here, so that the file knowledge lives in one place.

* :mod:`.attrs`     HDF5 attribute decoding (``bytes`` -> ``str``, JSON attributes);
* :mod:`.hdf5`      opening an HDF5 file read-only with an error naming it (the demo and episode readers');
* :mod:`.demos`     demo and counterpart files (robomimic layout, ``ectlab.data.demos``):
                    opening with named errors, demo names in natural order, scenes and layouts;
* :mod:`.paths`     pair-index paths (:func:`resolve_pair_path`: as written, else relative to the index);
* :mod:`.atomic`    atomic writes (a temporary name beside the target, renamed when complete);
* :mod:`.video`     the ffmpeg H.264 codec of rollout videos and the LeRobot export (imported on use);
* :mod:`.episodes`  evaluation-episode files (``ectlab.eval.cells.save_episodes``): opening
                    with named errors, episode names, the planar layout of a stored scene,
                    the instruction texts the stored episodes deliver.

A missing, truncated, corrupt or foreign file raises :class:`DemoFileError` /
:class:`EpisodeFileError` whose message names the path.  The module is light: it imports
h5py and the standard library only (the simulator's ``Scene`` lazily, in :func:`load_scene`).
"""
from .attrs import as_str, json_attr
from .demos import (DemoFileError, demo_layout, demo_names, demo_sort_key, iter_demos, load_scene,
                    open_counterpart_file, open_demo_file)
from .atomic import atomic_path, atomic_write_bytes, atomic_write_json, atomic_write_text, partial_path
from .episodes import EpisodeFileError, delivered_texts, episode_names, open_episode_file, scene_layout
from .paths import resolve_pair_path

__all__ = ["as_str", "json_attr", "DemoFileError", "demo_layout", "demo_names", "demo_sort_key", "iter_demos",
           "load_scene", "open_counterpart_file", "open_demo_file", "EpisodeFileError", "episode_names",
           "open_episode_file", "scene_layout", "delivered_texts", "resolve_pair_path", "atomic_path",
           "atomic_write_bytes", "atomic_write_json", "atomic_write_text", "partial_path"]
