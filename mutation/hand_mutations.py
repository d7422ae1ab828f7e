"""Hand mutations of the numba kernels, which mutmut cannot rewrite (it leaves decorated
functions alone, and a trampoline could not be compiled by numba anyway).

Each mutation replaces one snippet of one kernel (found exactly once in its file) in a scratch
copy of the checkout, runs the tests that guard that kernel there, and counts the mutation as
killed when they fail (or time out), survived when they pass. The checkout itself is never
written. Run alone: ``python mutation/hand_mutations.py [--only ID ...]``; ``make mutation``
runs it after mutmut (mutation/run.py) and puts the result in the same report.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scratch import REPO, copy_env, link_shared, make_copy  # noqa: E402

FAST = ["-m", "not slow", "-x", "-q", "-p", "no:cacheprovider", "-p", "no:xdist"]

SIM_TESTS = [
    "tests/unit/test_orca.py",
    "tests/unit/test_crowd.py",
    "tests/unit/test_crowd_frame.py",
    "tests/integration/test_orca_reference.py",
    "tests/property/test_plumbing.py",
    "tests/property/test_outcomes.py",
]
QUANTILE_TESTS = ["tests/unit/test_quantile.py", "tests/unit/test_conformal.py"]
CALIBRATION_TESTS = [
    "tests/unit/test_correction.py",
    "tests/integration/test_methods.py",
    "tests/integration/test_icp_behaviour.py",
]
PLAN_TESTS = ["tests/unit/test_plan.py", "tests/integration/test_plan_random.py"]


@dataclass(frozen=True)
class HandMutation:
    id: str
    path: str  # relative to the checkout
    kernel: str
    old: str
    new: str
    why: str
    tests: tuple[str, ...]


MUTATIONS = [
    HandMutation(
        "quantile-rank-boundary",
        "icp_pipeline/conformal/quantile.py",
        "_radii_kernel",
        "        if k <= n:\n            radii[j] = _select(column, k - 1)",
        "        if k < n:\n            radii[j] = _select(column, k - 1)",
        "a rank k = n (the largest score) is treated as undersized",
        tuple(QUANTILE_TESTS),
    ),
    HandMutation(
        "quantile-accepts-inf",
        "icp_pipeline/conformal/quantile.py",
        "_radii_kernel",
        "ok &= (x >= 0.0) & (x < np.inf)",
        "ok &= (x >= 0.0) & (x <= np.inf)",
        "an infinite score passes the check",
        tuple(QUANTILE_TESTS),
    ),
    HandMutation(
        "quantile-undersized-min",
        "icp_pipeline/conformal/quantile.py",
        "_radii_kernel",
        "            radii[j] = column.max()",
        "            radii[j] = column.min()",
        "undersized=max takes the smallest score",
        tuple(QUANTILE_TESTS),
    ),
    HandMutation(
        "quantile-partition-ties",
        "icp_pipeline/conformal/quantile.py",
        "_to_front",
        "store += (v <= pivot) if inclusive else (v < pivot)",
        "store += (v <= pivot) if inclusive else (v <= pivot)",
        "the strict partition also moves the ties (the sort fallback may hide it)",
        tuple(QUANTILE_TESTS),
    ),
    HandMutation(
        "orca-lp1-side",
        "icp_pipeline/sim/orca.py",
        "_linear_program1",
        "t = t_right if opt_x * dx + opt_y * dy > 0.0 else t_left",
        "t = t_left if opt_x * dx + opt_y * dy > 0.0 else t_right",
        "the direction optimum takes the wrong end of the feasible segment",
        tuple(SIM_TESTS),
    ),
    HandMutation(
        "orca-lp2-violation-sign",
        "icp_pipeline/sim/orca.py",
        "_linear_program2",
        "        if _det(ld[i, 0], ld[i, 1], lp[i, 0] - x, lp[i, 1] - y) > 0.0:\n"
        "            feasible, new_x, new_y = _linear_program1(",
        "        if _det(ld[i, 0], ld[i, 1], lp[i, 0] - x, lp[i, 1] - y) < 0.0:\n"
        "            feasible, new_x, new_y = _linear_program1(",
        "a satisfied ORCA half-plane is treated as violated and the other way round",
        tuple(SIM_TESTS),
    ),
    HandMutation(
        "crowd-time-horizon-constant",
        "icp_pipeline/sim/crowd.py",
        "_human_velocities",
        "                       p.time_horizon, out, work, nbr_idx, nbr_dist, n)",
        "                       5.0, out, work, nbr_idx, nbr_dist, n)",
        "issue 25's example: the configured ORCA time_horizon replaced by its default",
        tuple(SIM_TESTS),
    ),
    HandMutation(
        "crowd-neighbor-dist-constant",
        "icp_pipeline/sim/crowd.py",
        "_human_velocities",
        "orca_scene(pos, vel, pref, radii, vmax, p.dt, p.neighbor_dist, k_nbrs,",
        "orca_scene(pos, vel, pref, radii, vmax, p.dt, 10.0, k_nbrs,",
        "the configured ORCA neighbor_dist replaced by its default",
        tuple(SIM_TESTS),
    ),
    HandMutation(
        "crowd-collision-during-timeout",
        "icp_pipeline/sim/crowd.py",
        "_termination_flags",
        "flags[1, b] = not timed_out and collision",
        "flags[1, b] = collision",
        "a collision at the timeout step counts as a collision too (SPEC §1's precedence)",
        tuple(SIM_TESTS),
    ),
    HandMutation(
        "crowd-goal-tolerance-doubled",
        "icp_pipeline/sim/crowd.py",
        "_termination_flags",
        "reached = np.sqrt(gx * gx + gy * gy) < goal_tolerance",
        "reached = np.sqrt(gx * gx + gy * gy) < 2.0 * goal_tolerance",
        "the goal is reached at twice the configured tolerance",
        tuple(SIM_TESTS),
    ),
    HandMutation(
        "calibration-squared-score",
        "icp_pipeline/methods/calibration.py",
        "_scores_kernel",
        "scores[j, counts[j]] = np.sqrt(ex * ex + ey * ey)",
        "scores[j, counts[j]] = ex * ex + ey * ey",
        "the nonconformity score is the squared error",
        tuple(CALIBRATION_TESTS),
    ),
    HandMutation(
        "plan-clearance-dropped",
        "icp_pipeline/plan/kernels.py",
        "linearise",
        "lower[i, t] = nx * ox + ny * oy + clearance[t] + margin",
        "lower[i, t] = nx * ox + ny * oy + margin",
        "the MPC's collision rows lose the radius (bodies plus conformal radius)",
        tuple(PLAN_TESTS),
    ),
]


@dataclass
class Outcome:
    id: str
    path: str
    kernel: str
    why: str
    status: str  # killed, survived, timeout (counted as killed), error
    seconds: float
    detail: str


def _pytest(root: Path, tests: list[str], timeout: float) -> tuple[str, float, str]:
    tests = [t for t in tests if (root / t).exists()]
    cmd = [sys.executable, "-m", "pytest", *FAST, *tests]
    tic = time.monotonic()
    try:
        out = subprocess.run(cmd, cwd=root, env=copy_env(root), capture_output=True, text=True,
                             timeout=timeout)  # fmt: skip
    except subprocess.TimeoutExpired:
        return "timeout", time.monotonic() - tic, f"no result within {timeout:.0f} s"
    lines = (out.stdout.strip().splitlines() or [""])[-1:]
    status = {0: "survived", 1: "killed"}.get(out.returncode, f"error (exit {out.returncode})")
    if out.returncode not in (0, 1):
        lines = (out.stdout + out.stderr).strip().splitlines()[-5:]
    return status, time.monotonic() - tic, " | ".join(lines)


def _imports_from(root: Path) -> Path:
    code = "import icp_pipeline; print(icp_pipeline.__file__)"
    out = subprocess.run([sys.executable, "-c", code], cwd="/", env=copy_env(root),
                         capture_output=True, text=True, check=True)  # fmt: skip
    return Path(out.stdout.strip()).resolve()


def run(work: Path, only: list[str] | None = None, log=print) -> list[Outcome]:
    """Apply each hand mutation (all, or the ids in ``only``) in a scratch copy under
    ``work``; returns one Outcome each."""
    chosen = [m for m in MUTATIONS if not only or m.id in only]
    unknown = set(only or ()) - {m.id for m in MUTATIONS}
    if unknown:
        raise SystemExit(f"unknown hand mutation(s): {sorted(unknown)}")
    root = make_copy(work / "repo")
    link_shared(work)
    imported = _imports_from(root)
    if not imported.is_relative_to(root.resolve()):
        raise SystemExit(f"the scratch copy's tests would import {imported}, not the copy")
    for m in chosen:  # every snippet is where the list says, once
        count = (root / m.path).read_text().count(m.old)
        if count != 1:
            raise SystemExit(f"{m.id}: the snippet occurs {count} times in {m.path}")
    baselines: dict[tuple[str, ...], float] = {}
    outcomes = []
    for m in chosen:
        if m.tests not in baselines:  # the unmutated copy passes these tests, and how fast
            status, seconds, detail = _pytest(root, list(m.tests), timeout=3600)
            if status != "survived":
                raise SystemExit(f"the unmutated copy fails {list(m.tests)}: {detail}")
            baselines[m.tests] = seconds
            log(f"baseline {len(m.tests)} test files: {seconds:.0f} s")
        source = root / m.path
        original = source.read_text()
        source.write_text(original.replace(m.old, m.new))
        try:
            # numba compiles the mutated module afresh (a new versioned cache folder)
            limit = 3 * baselines[m.tests] + 300
            status, seconds, detail = _pytest(root, list(m.tests), timeout=limit)
        finally:
            source.write_text(original)
        outcomes.append(Outcome(m.id, m.path, m.kernel, m.why, status, seconds, detail))
        log(f"{m.id}: {status} ({seconds:.0f} s) {detail}")
    return outcomes


def markdown(outcomes: list[Outcome]) -> str:
    killed = sum(o.status in ("killed", "timeout") for o in outcomes)
    lines = [
        f"## Hand mutations of numba kernels: {killed}/{len(outcomes)} killed",
        "",
        "| id | kernel | mutation | result | s |",
        "| --- | --- | --- | --- | --- |",
    ]
    for o in outcomes:
        lines.append(f"| {o.id} | `{o.path}` `{o.kernel}` | {o.why} | {o.status} | "
                     f"{o.seconds:.0f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", help="hand mutation ids (default: all)")
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "mutation")
    parser.add_argument("--list", action="store_true", help="print the ids and stop")
    args = parser.parse_args(argv)
    if args.list:
        for m in MUTATIONS:
            print(f"{m.id}: {m.path} {m.kernel}: {m.why}")
        return 0
    outcomes = run(args.out / "hand", args.only)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "hand.json").write_text(json.dumps([asdict(o) for o in outcomes], indent=1))
    (args.out / "hand.md").write_text(markdown(outcomes))
    print(markdown(outcomes))
    return 0


if __name__ == "__main__":
    sys.exit(main())
