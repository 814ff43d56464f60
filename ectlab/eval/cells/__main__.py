"""``python -m ectlab.eval.cells`` (:func:`ectlab.eval.cells.cli.main`)."""
from .cli import main

main()
