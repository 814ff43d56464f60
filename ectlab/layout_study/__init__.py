"""The fixed-budget layout study (the paper's UR5e analog, Sec. 5.3 / App. H.1) and its
CALVIN analog: a pick-and-place task family demonstrated in four mirrored layouts,
budgets that spend a fixed number of demonstrations in one layout or over four, and the
App. H.1 evaluation cells (ID, paraphrase, attribute, unseen positions, unseen object +
position, Swap with companion models).

Submodules: :mod:`.family` (objects, layouts, task specs), :mod:`.demos` (expert
demonstrations per task and layout), :mod:`.budgets` (the demo selections of every
model), :mod:`.cells` (evaluation episodes), :mod:`.pipeline` (training configurations
and the workflow's training entry points), :mod:`.evaluation` (its evaluation entry
points: rollouts, oracle), :mod:`.tables` (the beyond_libero table and the figure).  The study's suite name is ``"layout"``; it is not one of the LIBERO-analog
:data:`ectlab.tasks.suites.SUITES` and changes none of their tasks or cells.
"""
