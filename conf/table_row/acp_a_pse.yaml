# @package _global_
# Paper Table 1, row acp_a_pse.
defaults:
  - override /method: acp_a
es: pse
fallback: cache  # the paper's infeasibility rule
