"""Mechanistic diagnostics (paper Sec. 4, App. D): what the action model reads, and what
replacing it does.

* :mod:`.cache` -- the representation the action model reads from an observation (the
  prefix family's per-layer prefix K/V cache, the cross family's backbone feature
  sequence), observation batches, and row / layer surgery on it;
* :mod:`.readout` -- scene-matched readout: rank the executed task among one candidate
  per trained instruction by cosine distance of that representation, against a TF-IDF
  baseline over the instruction texts, a mixed-scene control and chance;
* :mod:`.patching` -- single-call patching: decode with a candidate's cache and the same
  flow noise, L2 improvement toward the target's expert chunk, target specificity;
* :mod:`.injection` -- persistent injection: a policy adapter for the ordinary rollout
  runner that replaces the cache at every policy call by one computed once from the
  target task's initial observation and instruction.
"""
