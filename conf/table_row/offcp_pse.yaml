# @package _global_
# Paper Table 1, row offcp_pse.
defaults:
  - override /method: offcp
cs: 8
es: pse
fallback: cache  # the paper's infeasibility rule
