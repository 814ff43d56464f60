"""The six perturbation cells: their names, what each changes (:class:`Cell`,
:data:`CELL_INFO`), the nuisance / counterfactual split, the delivered-instruction
protocols, and what applying a cell to a base scene gives (:class:`Perturbed`) or raises
(:class:`CellError`)."""
from __future__ import annotations

from dataclasses import dataclass

from ...sim.scene import Scene

CELLS = ("id", "sem", "obj", "swap", "task", "env")
PROTOCOLS = ("fixed", "release")


@dataclass(frozen=True)
class Cell:
    name: str
    counterfactual: bool          # changes the required action (Delta_a = 1)
    delivers_perturbed_text: bool  # the cell's instruction differs from the original
    description: str


CELL_INFO: dict[str, Cell] = {
    "id": Cell("id", False, False, "training distribution, original instruction"),
    "sem": Cell("sem", False, True, "paraphrased instruction (unseen templates), same scene and goals"),
    "obj": Cell("obj", False, False, "object appearance changed (colour, scale, texture), types unchanged"),
    "swap": Cell("swap", True, False, "positions of a goal-relevant item and another exchanged, instruction unchanged"),
    "task": Cell("task", True, True, "new instruction and goal in the same scene, never demonstrated"),
    "env": Cell("env", False, False, "table colour, floor colour and light intensity changed"),
}
NUISANCE_CELLS = tuple(c for c in CELLS if not CELL_INFO[c].counterfactual)
COUNTERFACTUAL_CELLS = tuple(c for c in CELLS if CELL_INFO[c].counterfactual)


class CellError(RuntimeError):
    """A cell cannot be applied to this base scene (the caller redraws the scene)."""


@dataclass
class Perturbed:
    scene: Scene
    text: str
    goals: tuple
    info: dict
