"""Validity geometry of evaluation scenes: :mod:`ectlab.tasks.validity` (moved there so that
the counterpart stage needs no :mod:`ectlab.eval` module), re-exported under its old name."""
from ...tasks.validity import (CABINET_MIN_X, DRAWER_SIDE_MARGIN, MIN_CLEARANCE, PUSH_MIN_REACH,  # noqa: F401
                               beside_drawer, drawer_sweep, invalid_reason, object_radius, with_pos)
