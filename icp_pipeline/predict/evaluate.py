"""Held-out evaluation of the predictors: ADE/FDE on fresh simulated crowds.

``python -m icp_pipeline.predict.evaluate --seed S --episodes K [--humans 5,10,20]
[--checkpoint PATH] [--threads 1]`` simulates K episodes per crowd size from the evaluation split
of seed S (disjoint from every training and validation stream, see ``data``), cuts ICP's windows
(stride 3, full 5-frame histories), and prints a table and, as its last line, one JSON object
``{"cv": {"ade", "fde"}, "transformer": {"ade", "fde"}, "ratio": {...}, "per_humans": {...}}``.

Metrics are in metres over the T_pred = 5 step horizon, averaged over every human-window whose
five target steps are all valid (no end-goal change of that human within the horizon): ADE is
the mean distance over the five steps, FDE the distance at the fifth.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

import numpy as np
import torch

from icp_pipeline.predict.base import T_OBS, Predictor
from icp_pipeline.predict.cv import ConstantVelocity
from icp_pipeline.predict.data import DataConfig, generate
from icp_pipeline.predict.history import Windows
from icp_pipeline.predict.transformer import TransformerPredictor

EVAL_DATA = DataConfig(stride=3, min_history=T_OBS)
CHUNK = 4096  # scenes per predictor call


def errors(predictor: Predictor, win: Windows) -> tuple[np.ndarray, np.ndarray]:
    """Displacement errors of ``predictor`` on every scored human-window of ``win``.

    Returns ade (M,) and fde (M,) for the M human-windows whose T_pred target steps are valid.
    """
    pred = np.concatenate(
        [
            predictor.predict(win.history[k : k + CHUNK], win.valid[k : k + CHUNK])
            for k in range(0, len(win.history), CHUNK)
        ]
    )
    dist = np.linalg.norm(pred - win.target, axis=-1)  # (W, N, T_pred)
    scored = win.target_valid.all(axis=-1)
    return dist.mean(axis=-1)[scored], dist[..., -1][scored]


def summary(ade: np.ndarray, fde: np.ndarray) -> dict[str, float]:
    return {"ade": float(ade.mean()), "fde": float(fde.mean())}


def evaluate(
    predictors: dict[str, Predictor], seed: int, episodes: int, humans: Sequence[int]
) -> dict:
    """Metrics of each predictor per crowd size and pooled over all of them (JSON-ready)."""
    pooled: dict[str, list[list[np.ndarray]]] = {name: [[], []] for name in predictors}
    per_humans = {}
    for n in humans:
        win = generate(seed, "evaluation", episodes, EVAL_DATA, humans=n)[n]
        row: dict = {}
        for name, predictor in predictors.items():
            ade, fde = errors(predictor, win)
            pooled[name][0].append(ade)
            pooled[name][1].append(fde)
            row[name] = summary(ade, fde)
            row["human_windows"] = len(ade)
        per_humans[str(n)] = row
    result = {
        name: summary(np.concatenate(a), np.concatenate(f)) for name, (a, f) in pooled.items()
    }
    if "cv" in result:
        for name in predictors:
            if name != "cv":
                result[f"ratio_{name}"] = {
                    k: result[name][k] / result["cv"][k] for k in ("ade", "fde")
                }
                for row in per_humans.values():
                    row[f"ratio_{name}"] = {k: row[name][k] / row["cv"][k] for k in ("ade", "fde")}
    result.update(per_humans=per_humans, seed=seed, episodes=episodes, humans=list(humans))
    return result


def parse_humans(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError as err:
        raise argparse.ArgumentTypeError(
            f"--humans: expected integers like 5,10,20, got {text!r}"
        ) from err
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"--humans: need positive integers, got {text!r}")
    return values


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m icp_pipeline.predict.evaluate", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--episodes", type=int, required=True, help="episodes per crowd size")
    parser.add_argument("--humans", type=parse_humans, default=[5, 10, 20])
    parser.add_argument(
        "--checkpoint", default=None, help="transformer checkpoint (default: shipped)"
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes: must be >= 1, got {args.episodes}")
    torch.set_num_threads(args.threads)
    predictors: dict[str, Predictor] = {
        "cv": ConstantVelocity(),
        "transformer": TransformerPredictor.from_checkpoint(args.checkpoint),
    }
    result = evaluate(predictors, args.seed, args.episodes, args.humans)
    print(
        f"{'humans':>6} {'windows':>8} {'cv ADE':>8} {'cv FDE':>8} {'tf ADE':>8} {'tf FDE':>8} "
        f"{'ADE ratio':>9} {'FDE ratio':>9}"
    )
    rows = [(k, r) for k, r in result["per_humans"].items()] + [("all", result)]
    for key, r in rows:
        n_win = r.get(
            "human_windows", sum(v["human_windows"] for v in result["per_humans"].values())
        )
        print(
            f"{key:>6} {n_win:>8} {r['cv']['ade']:8.4f} {r['cv']['fde']:8.4f} "
            f"{r['transformer']['ade']:8.4f} {r['transformer']['fde']:8.4f} "
            f"{r['ratio_transformer']['ade']:9.3f} {r['ratio_transformer']['fde']:9.3f}"
        )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
