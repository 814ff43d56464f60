"""Data: the scripted expert, its demonstrations and the ECT counterparts built from them
(stages 1-2), with their tables and figures.

* :mod:`.expert` -- the scripted expert: EEF waypoint plans from ground truth, the path
  follower, DART perturbations;
* :mod:`.demos` -- expert demonstrations in the robomimic / LIBERO HDF5 layout, and the
  demo-statistics table;
* :mod:`.transforms` -- the scene and path maps (mirror, shift) of the counterpart construction;
* :mod:`.counterparts` -- counterpart construction with replay filtering, the pair index
  and the yield table;
* :mod:`.separability` -- visual separability of the counterpart constructions (a table);
* :mod:`.figures` -- figures of the task set, demonstrations, counterparts and training
  curves, and :func:`~.figures.save_figure` (PNG / PDF without timestamps), which every
  stage's figures use.

Nothing is imported here: a rule script's code digest holds only the modules it imports.
"""
