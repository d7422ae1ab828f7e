# Offline conformal prediction (SPEC §5): calibrated once at t = 0, robot invisible.
defaults:
  - /calibration@calibration: orca
  - _self_
_target_: icp_pipeline.methods.OffCp
_partial_: true
es: ${es}
fallback: ${fallback}
dt: ${physics.time_step}
cs: ${cs}
alpha: ${alpha}
undersized: max
robot_in_predictor: true  # windows show the invisible robot to the predictor (authors' code)
windows: simulated        # calibration windows: simulated (SPEC §4) | anchored | both | matched
