# @package _global_
# The fallback study (issue 26, docs/results/fallback.md): what an MPC method does when no plan
# is feasible, the paper's cache against the evasion, for every conformal method and ACP-W with a
# floor under δ, at 10, 15 and 20 humans under both test crowds; 100 paired cases per cell on a
# seed no other study uses (PSE, transformer). Run with
#   python -m icp_pipeline -m experiment=fallback
# then python -m icp_pipeline.analysis runs/fallback --out docs/results/fallback --only fallback
defaults:
  - override /launcher: joblib
  - override /record: none
name: fallback
cases: 100
es: pse
seed: 31
progress: false

hydra:
  sweeper:
    params:
      method: icp,aicp,acp_w,acp_w_floor,acp_a,offcp
      fallback: cache,evade
      humans: 10,15,20
      simulator: orca,social_force
