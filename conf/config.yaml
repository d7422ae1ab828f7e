# Primary config of `python -m icp_pipeline`. Values only; every component is built from the
# `_target_` of its group, and the shorthands below fan out into the groups by interpolation, so
# `-m humans=5,10,15,20 ni=3 cs=8` sweeps what the paper sweeps. Types of the keys of this file
# are checked when the config is composed (schema `job_schema`, icp_pipeline/instantiate.py).
defaults:
  - job_schema
  - _self_   # before the groups: table rows and experiments override the values below
  - scenario: circle_crossing
  - simulator: orca
  - predictor: transformer
  - planner: scp_osqp
  - method: icp
  - record: mcap
  - launcher: basic
  - optional table_row: null
  - optional claim_row: null   # rows of the claims study (conf/experiment/claims.yaml)
  - optional experiment: null

# --- shorthands -------------------------------------------------------------------------------
humans: 10          # humans per episode
ni: 3               # ICP iterations
cs: 8               # calibration episodes per iteration (ICP, OffCP)
es: pse             # execution scheme: pse (5 plan steps, then replan) | sse (replan every step)
fallback: evade     # MPC methods without a feasible plan: evade (the most clearance from the
                    # current predictions and radii) | cache (follow the earlier plan, the paper's;
                    # Table 1 rows and the claims study); docs/results/fallback/fallback.md
alpha: 0.05         # miscoverage per prediction step
cases: 10           # test cases per configuration
seed: 0             # base seed: case k uses SeedSequence([seed, k])

# --- physical constants, defined once and interpolated into every consumer ---------------------
physics:
  time_step: 0.25       # s between frames (simulator, planner, methods, predictor card, logs)
  robot_radius: 0.4     # m body radius (collision distance = robot_radius + human_radius)
  human_radius: 0.4     # m
  goal_tolerance: 0.4   # m: the robot has reached its goal
  t_obs: 5              # observed frames per prediction
  t_pred: 5             # predicted frames (and constrained plan steps)

# --- the job ----------------------------------------------------------------------------------
name: default       # experiment name: the folder under runs/
overwrite: false    # re-run cases whose results exist (otherwise a re-run resumes)
progress: true      # progress bar
allow_mixed_versions: false  # resume a job whose cases were computed by another code version
allow_mixed_numerics: false  # write results from a process that breaks the numerics contract
shard:
  index: 0          # this job runs the cases k with k % count == index
  count: 1
limits:             # bounds that protect the machine, checked before any work (README "Limits")
  max_steps: 10000              # steps per test episode (simulator.limits.time_limit / time step)
  max_memory: 0.25              # share of this machine's RAM the arrays a case plans may take
  max_calibration_episodes: 256 # episodes per calibration (the method's cs, ACP's offline_cs)

hydra:
  job:
    name: icp_pipeline
    chdir: false
  output_subdir: null   # the job folder holds the pipeline's own config.yaml
  run:
    dir: runs/${name}/${job_folder:${hydra:runtime.choices.method},${hydra:runtime.choices.predictor},${hydra:runtime.choices.simulator},${hydra:runtime.choices.scenario}}
  sweep:
    dir: runs/${name}
    subdir: ${job_folder:${hydra:runtime.choices.method},${hydra:runtime.choices.predictor},${hydra:runtime.choices.simulator},${hydra:runtime.choices.scenario}}
  callbacks:
    validate_sweep:
      _target_: icp_pipeline.__main__.ValidateSweep
