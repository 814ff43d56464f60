"""Exports of ectlab data into other projects' dataset formats.

* :mod:`ectlab.export.lerobot`: demonstrations and counterparts as a LeRobot dataset
  (format v3.0), written with pyarrow and the ffmpeg of imageio-ffmpeg (LeRobot itself
  is not needed).  Run ``python -m ectlab.export.lerobot --help``.
"""
