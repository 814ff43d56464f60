"""Exports of ectlab data into other projects' dataset formats.

* :mod:`ectlab.export.lerobot`: demonstrations and counterparts as a LeRobot dataset
  (format v3.0), written with pyarrow and the ffmpeg of imageio-ffmpeg (LeRobot itself
  is not needed).  Run ``python -m ectlab.export.lerobot --help``.  Its parts:
  :mod:`~ectlab.export.lerobot_layout`, :mod:`~ectlab.export.lerobot_scan`,
  :mod:`~ectlab.export.lerobot_stats`, :mod:`~ectlab.export.lerobot_video`,
  :mod:`~ectlab.export.lerobot_write`; :mod:`~ectlab.export.lerobot_load` reads an export
  back through LeRobot itself (run in LeRobot's own environment).
"""
