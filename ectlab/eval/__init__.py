"""Evaluation: perturbation cells, the scripted oracle, vectorized rollouts, behaviour labels.

* :mod:`.instruction_grammar` -- the instruction language of the task set: goal tuples rendered
  as training-style text, paraphrase templates never used in training, and the
  semantics of the spatial relations ("next to", "farthest from", ...).
* :mod:`.cells` -- the six perturbation cells (id, sem, obj, swap, task, env), the
  :class:`~.cells.Episode` record and its HDF5 storage.
* :mod:`.oracle` -- a scripted oracle that parses the *delivered* text and runs the
  ground-truth expert; the per-suite x cell check of every cell's executability.
* :mod:`.rollout` -- lockstep vectorized policy evaluation with batched inference,
  parquet records and filmstrips.
* :mod:`.policy_adapter` -- a trained flow-matching policy in the rollout's ``act``
  interface, and checkpoint loading with errors that name the path.
* :mod:`.external` -- bring your own policy: factory specs and two reference policies;
  :mod:`.remote` -- a policy served elsewhere over openpi's websocket protocol
  (:mod:`.wire`: msgpack + numpy, the key map; the server is :mod:`ectlab.eval.serve`).
* :mod:`.video` -- rollout videos: agent-view frames of every control step as H.264 mp4.
* :mod:`.labels` -- automatic (not human) behaviour labels: source completion,
  nearest-demonstration task, coarse label, and the swap-and-shift stress probe.
"""
