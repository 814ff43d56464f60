"""The evaluation episode record (:class:`Episode`) and the delivered-instruction rule
(:func:`delivered_instruction`, paper App. B)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...sim.env import ManipulationEnv
from ...sim.scene import Scene
from .registry import PROTOCOLS


@dataclass
class Episode:
    suite: str
    task: str
    cell: str
    episode: int
    counterfactual: bool
    instruction: str              # delivered to the policy
    cell_instruction: str         # the cell's own text (what the goals correspond to)
    source_instruction: str       # the source task's training instruction
    goals: tuple                  # predicates scored at the terminal state
    source_goals: tuple           # the source task's predicates
    scene_json: str
    init_state: np.ndarray        # env.get_state() right after reset()
    image_size: int = 64
    control_hz: float = 20.0
    physics_dt: float = 0.002
    seed: int = 0
    protocol: str = "fixed"
    info: dict = field(default_factory=dict)

    @property
    def scene(self) -> Scene:
        return Scene.from_json(self.scene_json)

    @property
    def key(self) -> str:
        return f"{self.suite}/{self.task}/{self.cell}/{self.episode}"

    def make_env(self, render: bool = True, image_size: int | None = None) -> ManipulationEnv:
        return ManipulationEnv(self.scene, image_size or self.image_size, self.control_hz, self.physics_dt,
                               render=render)

    def __eq__(self, other) -> bool:   # dataclass eq cannot compare arrays
        if not isinstance(other, Episode):
            return NotImplemented
        a, b = self.__dict__, other.__dict__
        return all((np.array_equal(a[k], b[k]) if k == "init_state" else a[k] == b[k]) for k in a)


def delivered_instruction(cell_text: str, source_text: str, protocol: str = "fixed") -> str:
    """What the policy receives (App. B): the cell's text (``fixed``), or always the source
    task's wording (``release``: LIBERO-PRO's released code reads it from the file name)."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; known: {PROTOCOLS}")
    return cell_text if protocol == "fixed" else source_text
