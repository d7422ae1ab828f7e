# @package _global_
# Paper Table 1, row acp_w_pse.
defaults:
  - override /method: acp_w
es: pse
fallback: cache  # the paper's infeasibility rule
