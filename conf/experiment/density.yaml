# @package _global_
# Paper Figure 3: CR and NT against crowd density (PSE), with both fallbacks of the MPC methods
# (the paper's cache and the evasion, issue 26; the ORCA robot has none: one job). Run with
#   python -m icp_pipeline -m experiment=density
defaults:
  - override /launcher: joblib
  - override /record: none
name: density
cases: 100
es: pse

hydra:
  sweeper:
    params:
      method: icp,offcp,acp_a,acp_w,orca
      humans: 5,10,15,20
      fallback: cache,evade
