# The learned interaction-aware transformer (SPEC §2); its card must match the settings below.
_target_: icp_pipeline.predict.transformer.TransformerPredictor.from_checkpoint
checkpoint: ${shipped_checkpoint:}  # the checkpoint shipped with the package; or a path
time_step: ${physics.time_step} # checked against the checkpoint's card
t_obs: ${physics.t_obs}
t_pred: ${physics.t_pred}
scenario: ${scenario._target_}
