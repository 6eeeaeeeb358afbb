"""The World with its period in the compiled core: `_compiled.step_world` on the World's own
MuJoCo model and data, the simulator's `engine: compiled`. `World.step` stays the reference;
the in-process runs, which step through the same function, are compared with it bag for bag
(test_compiled), and this class is compared with it step for step (test_world)."""

from __future__ import annotations

import numpy as np

from sim_bridge.world import World


class CompiledWorld(World):
    """A World whose step, applied wrench and contact wrench live in a `_compiled.WorldState`
    (mirrored into the World's own attributes, which every measurement reads)."""

    def __init__(self, robot, **kwargs):
        super().__init__(robot, **kwargs)
        from dvrk_impedance.model.robot_terms import _compiled

        self._step_world = _compiled.step_world
        self._layout = _compiled.world_layout(*self.compiled_layout())
        self._state = _compiled.WorldState()
        self.compiled_state(self._state)

    def step(self) -> bool:
        state = self._state
        stable = self._step_world(self._layout, state)
        self.steps = state.steps
        if state.has_cf:
            self._cf_w = np.array(state.cf_w)
        elif self._cf_w is not None:
            self._cf_w = None
        if not stable:
            self.went_unstable()
        return stable

    def set_applied_wrench(self, w) -> None:
        super().set_applied_wrench(w)
        self.compiled_state(self._state)

    def reset(self) -> None:
        super().reset()
        state = getattr(self, "_state", None)  # (World.__init__ resets before it exists)
        if state is not None:
            self.compiled_state(state)
