# Adaptive ICP (SPEC §11): ICP's simulated calibration (every ICP setting, its windows included,
# from icp.yaml) corrected online from the real lagged τ-step misses, per τ, ACI-style.
defaults:
  - icp
  - _self_
_target_: icp_pipeline.methods.Aicp
correction: offset   # offset (r_sim + θ, quantile tracking) | level (ACI level of the simulated scores) | scale (r_sim·e^θ, naive)
gamma: 0.01          # step: offset — fraction of the bound B^τ per update; level, scale — as ACI
gamma_start: 0.1     # null, or the first update's step, decaying as gamma_start/k to gamma
aggregation: max     # the humans' misses of one frame: max (worst human, as ACP-W) | mean
bound_speed: 1.5     # m/s: radii saturate at B^τ = bound_speed·τ·dt (finite)
theta_min: 0.0       # m, lowest offset (0: never plan with less than ICP's radius)
feedback_from: 0     # first frame whose predictions give feedback (0: every frame; 4 = T_obs − 1: full histories only)
relax: correction    # infeasible corrected solve, before the fallback: correction (halve, then drop the correction) | margins (that, then no margin) | none (ICP's)
