"""One ICP planning step (NI = 3, CS = 8, N = 10): median time and its split by stage, beside the
DESIGN target and the figure at 7a5421a (``PREVIOUS_COMMIT``).

Run: .venv/bin/python benchmarks/bench_icp.py [--predictor transformer|cv] [--steps 60]
     [--gc on|freeze|off] [--horizon 25]
Planning steps are taken from real closed-loop episodes (PSE), so the crowd states are realistic.
"total" is the sum of the stage timings (what a case's ``plan_time_mean`` averages); "wall" is
the whole planning call, the glue between the stages included, and its CPU time (this
thread's: what the step costs when the shared machine is busy; wall ≈ CPU when it is quiet).
``--gc freeze`` moves everything alive after the warm-up episode out of the collector's reach
(``gc.freeze``), ``off`` disables the collector while timing. ``--horizon K`` also times ICP
with the calibration simulating the plan's first K steps only, on the same episodes (0: skip).
"""

from __future__ import annotations

import icp_pipeline  # noqa: F401  (first: the numerics contract pins numpy and BLAS)

import argparse
import gc
import time

import numpy as np
from common import figure, load_average, print_figures

from icp_pipeline.eval.runner import run_episode
from icp_pipeline.methods import CalibrationSimulator, Icp
from icp_pipeline.plan import MpcConfig, ScpOsqpPlanner
from icp_pipeline.sim import CrowdConfig, case_rng, circle_crossing

STAGES = ("predict", "mpc", "simulate", "predict_calibration", "quantile")
TARGET_MS = 10.0  # DESIGN "Speed"
PREVIOUS_MS = 17.9  # at 7a5421a, `make bench` on a quiet machine (DESIGN)


def make_predictor(name: str):
    if name == "cv":
        from icp_pipeline.predict.cv import ConstantVelocity

        return ConstantVelocity()
    from icp_pipeline.predict.transformer import TransformerPredictor

    return TransformerPredictor.from_checkpoint()


def timed_method(predictor, walls: dict, horizon: int | None = None) -> Icp:
    """ICP (PSE, NI = 3, CS = 8) whose planning calls record (wall, CPU) by decision in
    ``walls``; ``horizon``: the calibration simulator's (None: the whole plan)."""
    method = Icp(predictor, ScpOsqpPlanner(MpcConfig()), es="pse", dt=0.25, ni=3, cs=8,
                 calibration=CalibrationSimulator(time_step=0.25, horizon=horizon))  # fmt: skip
    plan = method.plan

    def timed_plan(observation, decision) -> None:
        tic, cpu = time.perf_counter(), time.thread_time()
        plan(observation, decision)
        walls[id(decision)] = time.perf_counter() - tic, time.thread_time() - cpu

    method.plan = timed_plan
    return method


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--predictor", default="transformer", choices=("transformer", "cv"))
    parser.add_argument("--steps", type=int, default=60, help="planning steps to time")
    parser.add_argument("--gc", default="on", choices=("on", "freeze", "off"))
    parser.add_argument("--horizon", type=int, default=25,
                        help="calibration horizon timed beside the default (0: skip)")  # fmt: skip
    args = parser.parse_args()
    load = load_average()
    predictor = make_predictor(args.predictor)
    walls: dict[int, tuple[float, float]] = {}
    methods = {None: timed_method(predictor, walls)}
    if args.horizon:
        methods[args.horizon] = timed_method(predictor, walls, args.horizon)
    for method in methods.values():  # warm-up: compile, caches
        run_episode(
            circle_crossing(10, case_rng(99, 0)),
            method,
            CrowdConfig(),
            method_rng=np.random.default_rng(0),
        )
    if args.gc == "freeze":
        gc.collect()
        gc.freeze()
    elif args.gc == "off":
        gc.disable()
    steps: dict = {key: [] for key in methods}
    case = 0
    while min(len(s) for s in steps.values()) < args.steps:
        for key, method in methods.items():  # the same episodes, interleaved (same load)
            result = run_episode(
                circle_crossing(10, case_rng(7, case)),
                method,
                CrowdConfig(),
                method_rng=np.random.default_rng(case),
            )
            steps[key] += [d for d in result.decisions if d.planned and d.mpc_solves == 4]
        case += 1
    gc.enable()

    def medians(decisions) -> tuple[float, float, float]:
        total = np.median([sum(d.timings.values()) for d in decisions])
        wall, cpu = np.median([walls[id(d)] for d in decisions], axis=0)
        return 1e3 * total, 1e3 * wall, 1e3 * cpu

    total, wall, cpu = medians(steps[None])
    rows = [
        figure("ICP planning step (total of stages)", total, "ms", TARGET_MS, PREVIOUS_MS),
        figure("ICP planning step (wall of the call)", wall, "ms"),
        figure("ICP planning step (CPU time of the call)", cpu, "ms"),
    ]
    for stage in STAGES:
        ms = np.array([d.timings.get(stage, 0.0) for d in steps[None]]) * 1e3
        rows.append(figure(f"  {stage} ({np.median(ms) / total:.0%})",
                           float(np.median(ms)), "ms"))  # fmt: skip
    if args.horizon:  # the option, side by side (docs/results/speed.md)
        total, wall, cpu = medians(steps[args.horizon])
        what = f"ICP step, calibration horizon {args.horizon}"
        rows.append(figure(f"{what} (total of stages)", total, "ms", TARGET_MS, PREVIOUS_MS))
        rows.append(figure(f"{what} (CPU time of the call)", cpu, "ms"))
    print(
        f"predictor {args.predictor}, {len(steps[None])} full planning steps (4 MPC solves each), "
        f"{case} episodes, gc {args.gc}"
    )
    print_figures(rows, load)


if __name__ == "__main__":
    main()
