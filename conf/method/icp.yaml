# Interaction-aware conformal prediction (SPEC §4). The pipeline supplies predictor and planner.
defaults:
  - /calibration@calibration: orca
  - _self_
_target_: icp_pipeline.methods.Icp
_partial_: true
es: ${es}
fallback: ${fallback}
dt: ${physics.time_step}
ni: ${ni}
cs: ${cs}
alpha: ${alpha}
undersized: max           # rank above n: max (largest score, counted) | inf
human_goals: "true"       # the calibration simulator knows the humans' goals: "true" | inferred
v_pref_range: [0.5, 1.5]  # m/s, speeds assumed with human_goals=inferred
robot_visible: true       # the simulated humans see the robot; false = blind-ICP ablation
robot_in_predictor: true  # calibration windows show the simulated robot to the predictor (code)
windows: matched          # calibration windows: matched (anchored to the real history while it is
                          # shorter than T_obs, then simulated; docs/results/windows.md) | simulated
                          # (SPEC §4, the Python default) | anchored | both
