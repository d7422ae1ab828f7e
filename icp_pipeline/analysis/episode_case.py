"""The case the reproduction shows as an episode: the largest paired coverage difference.

``python -m icp_pipeline.analysis.episode_case RUNS [--print case|note]`` reads the job folders
under RUNS (e.g. the Table 1 runs), pairs ICP (NI = 3, CS = 8) and OffCP (CS = 8) of one
execution scheme case by case, and picks, among the cases both completed successfully, the one
with the largest ICP − OffCP difference in CR (SPEC §8; ties: the lowest case index). It prints
the case index (``--print case``, default) or a one-line note saying how it was chosen
(``--print note``). ``make results`` records that case with ``record=mcap`` for both methods
(``shard.count=<cases> shard.index=<case>`` runs only it, with the same scenario).
"""

from __future__ import annotations

import argparse
import sys

import pandas as pd

from icp_pipeline.analysis import style
from icp_pipeline.analysis.figures import reference_configurations, select
from icp_pipeline.analysis.tables import AnalysisInputError, load_runs, pair_cases


def choose(
    cases: pd.DataFrame,
    left: str = "icp",
    right: str = "offcp",
    es: str = "pse",
    ni: int = 3,
    cs: int = 8,
    metric: str = "cr",
) -> tuple[int, str]:
    """(case index, note) of the largest paired ``left − right`` difference of ``metric``.

    Raises AnalysisInputError when a method is missing or no pair has both values.
    """
    masks = {}
    scheme = cases[cases["es"] == es]
    for method in (left, right):
        configs = reference_configurations(scheme[scheme["method"] == method], ni, cs, ("method",))
        if configs.empty:
            raise AnalysisInputError(f"no {style.name(method)} job with ES={es.upper()}")
        masks[method] = select(cases, configs.iloc[0])
    pairs = pair_cases(cases, masks[left], masks[right])
    ok = pairs["success_left"].fillna(False) & pairs["success_right"].fillna(False)
    pairs = pairs[ok.astype(bool)].dropna(subset=[f"{metric}_left", f"{metric}_right"])
    if pairs.empty:
        raise AnalysisInputError(
            f"no case where {style.name(left)} and {style.name(right)} both reached the goal"
        )
    difference = (pairs[f"{metric}_left"] - pairs[f"{metric}_right"]).astype(float)
    best = pairs.assign(d=difference).sort_values(["d", "case"], ascending=[False, True]).iloc[0]
    note = (
        f"Case {int(best['case'])} of {pairs['case'].nunique()} paired cases "
        f"({int(best['humans'])} humans, {es.upper()}, seed {best['seed']}): the largest "
        f"{style.name(left)} − {style.name(right)} difference in {metric.upper()} "
        f"({best[f'{metric}_left']:.2f} against {best[f'{metric}_right']:.2f})"
    )
    return int(best["case"]), note


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m icp_pipeline.analysis.episode_case")
    p.add_argument("runs", metavar="RUN", nargs="+", help="job folders or folders of them")
    p.add_argument("--print", dest="what", choices=("case", "note"), default="case")
    p.add_argument("--es", default="pse", choices=("pse", "sse"))
    args = p.parse_args(argv)
    try:
        case, note = choose(load_runs(args.runs).cases, es=args.es)
    except AnalysisInputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(case if args.what == "case" else note)
    return 0


if __name__ == "__main__":
    sys.exit(main())
