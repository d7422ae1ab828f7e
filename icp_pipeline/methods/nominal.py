"""MPC that trusts the predictions: zero radii (the baseline without conformal margins)."""

from __future__ import annotations

import numpy as np

from icp_pipeline.methods.base import Decision, Observation
from icp_pipeline.methods.mpc import MpcMethod


class NominalMpc(MpcMethod):
    name = "nominal"

    def plan(self, observation: Observation, decision: Decision) -> None:
        predictions = self.predict(observation, decision)
        radii = np.zeros(predictions.shape[1])
        decision.radii = radii
        self.commit(self.solve(observation, decision, predictions, radii))
