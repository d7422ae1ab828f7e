# Primary config of `python -m icp_pipeline`. Values only; the shorthands below fan out into the
# groups by interpolation, so `-m humans=5,10,15,20 ni=3 cs=8` sweeps what the paper sweeps.
defaults:
  - _self_   # first: table rows and experiments override the values below
  - method: icp
  - predictor: transformer
  - simulator: orca
  - planner: scp_osqp
  - scenario: circle_crossing
  - record: mcap
  - launcher: basic
  - optional table_row: null
  - optional experiment: null

# --- shorthands -------------------------------------------------------------------------------
humans: 10          # humans per episode
ni: 3               # ICP iterations
cs: 8               # calibration episodes per iteration (ICP, OffCP)
es: pse             # execution scheme: pse (5 plan steps, then replan) | sse (replan every step)
alpha: 0.05         # miscoverage per prediction step
cases: 10           # test cases per configuration
seed: 0             # base seed: case k uses SeedSequence([seed, k])

# --- the job ----------------------------------------------------------------------------------
name: default       # experiment name: the folder under runs/
overwrite: false    # re-run cases whose results exist (otherwise a re-run resumes)
progress: true      # progress bar
shard:
  index: 0          # this job runs the cases k with k % count == index
  count: 1
run_name: ${method.name}_${es}_h${humans}_ni${ni}_cs${cs}_a${alpha}_${predictor.name}_${simulator.name}_${planner.name}_s${seed}${shard_suffix:${shard.index},${shard.count}}

hydra:
  run:
    dir: runs/${name}/${run_name}
  sweep:
    dir: runs/${name}
    subdir: ${run_name}
  job:
    chdir: false
