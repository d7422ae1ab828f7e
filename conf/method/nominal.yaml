# MPC that trusts the predictions (zero radii).
_target_: icp_pipeline.methods.NominalMpc
_partial_: true
es: ${es}
fallback: ${fallback}
dt: ${physics.time_step}
