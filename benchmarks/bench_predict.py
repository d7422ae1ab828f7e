"""Predictor inference time: one window and one ICP iteration's windows, against the DESIGN target.

The ICP batch is 8 calibration episodes x 14 windows = 112 scenes of 11 agents (robot + 10
humans), one call (``predict.inference``: numba and OpenBLAS on one thread, the numerics
contract).

Figures beside the DESIGN target and the figures at 7a5421a (``PREVIOUS_COMMIT``); each is the
median of ``--rounds`` rounds of medians.

Run: .venv/bin/python benchmarks/bench_predict.py [--rounds 5]
"""

from __future__ import annotations

import icp_pipeline  # noqa: F401  (first: the numerics contract pins numpy and BLAS)

import argparse

import numpy as np
from common import figure, load_average, median_time, print_figures

from icp_pipeline.predict import ConstantVelocity, TransformerPredictor, Windows, windows
from icp_pipeline.sim import (
    CrowdConfig,
    GoalDynamics,
    Rollout,
    case_rng,
    circle_crossing,
    from_scenarios,
    rollout,
)

TARGET_MS = {("transformer", 112): 3.0}  # DESIGN "Speed"
PREVIOUS_MS = {("transformer", 112): 3.4}  # at 7a5421a (DESIGN, quiet machine)


def icp_rollout() -> Rollout:
    """8 calibration episodes of 49 steps, 10 humans (one ICP iteration's simulation)."""
    cfg = CrowdConfig(goals=GoalDynamics(goal_shifts=True))
    state = from_scenarios([circle_crossing(10, case_rng(0, 0))] * 8, cfg, np.random.default_rng(0))
    return rollout(state, np.linspace(state.robot_pos[0], state.robot_goal[0], 50), cfg)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=5, help="rounds of medians (median taken)")
    args = parser.parse_args()
    load = load_average()
    rec = icp_rollout()
    rounds = max(1, args.rounds)

    def ms(fn, repeat: int, warmup: int = 5) -> float:
        times = [median_time(fn, repeat=repeat, warmup=warmup) for _ in range(rounds)]
        return 1e3 * float(np.median(times))

    def build() -> Windows:
        return windows(rec.robot, rec.humans, rec.human_id, rec.n_frames, stride=3)

    history, valid = build()[:2]
    assert history.shape == (112, 11, 5, 2), history.shape
    rows = [figure("windows(): 8 episodes -> 112 scenes", ms(build, 300), "ms")]
    predictors = {"cv": ConstantVelocity(), "transformer": TransformerPredictor.from_checkpoint()}
    for name, predictor in predictors.items():
        for scenes in (1, 112):
            h, v = history[:scenes], valid[:scenes]
            value = ms(lambda p=predictor, h=h, v=v: p.predict(h, v), 300, warmup=20)
            rows.append(
                figure(
                    f"{name}, {scenes} scene(s) x 11 agents",
                    value,
                    "ms",
                    TARGET_MS.get((name, scenes)),
                    PREVIOUS_MS.get((name, scenes)),
                )
            )
    print_figures(rows, load)


if __name__ == "__main__":
    main()
