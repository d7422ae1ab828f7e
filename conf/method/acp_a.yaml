# Adaptive conformal prediction, mean over humans (SPEC §6, revised: bounded ACP).
defaults:
  - /calibration@calibration: orca   # the offline (OffCP-style, robot-blind) calibration at t = 0
  - _self_
_target_: icp_pipeline.methods.Acp
_partial_: true
es: ${es}
fallback: ${fallback}
dt: ${physics.time_step}
aggregation: mean
gamma: 0.05
alpha: ${alpha}
window: 30                  # frames of scores kept (7.5 s)
# A miss against a radius computed from no scores (radius 0 early on) updates δ: true is
# SPEC §6 read literally; false leaves δ alone for those (see methods/acp.py).
uncalibrated_update: true
# Bounded ACP: pad a τ's window with the offline scores while it holds fewer than n_min scores
# (the rank needs n >= (1-δ)/δ; 100 keeps it defined down to δ ≈ 0.01); 0 = no padding.
n_min: 100
# Radius when δ <= 0 or the rank exceeds n: max (largest score of the padded set) |
# bound (bound_speed·τ·Δt) | inf (the literal first reconstruction: use with n_min=0).
saturation: max
bound_speed: 1.5            # m/s, for saturation=bound
delta_min: null             # null (SPEC §6) | a floor under δ: the radius stays a window quantile
offline_cs: ${cs}           # offline calibration episodes (not `cs`: ACP has no online CS)
robot_in_predictor: true    # offline windows show the invisible robot to the predictor (as OffCP)
