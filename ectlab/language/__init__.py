"""Language: the frozen instruction embeddings (stage 3's input, the ``embed_instructions``
rule).

* :mod:`.embeddings` -- all-MiniLM-L6-v2 loaded offline, mean-pooled and L2-normalised
  embeddings, and the ``.npz`` store that training and evaluation read;
* :mod:`.texts` -- the instruction strings the rule embeds (the configured tasks' training
  instructions and the stored evaluation episodes' delivered texts).

Nothing is imported here: a rule script's code digest holds only the modules it imports.
"""
