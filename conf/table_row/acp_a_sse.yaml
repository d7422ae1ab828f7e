# @package _global_
# Paper Table 1, row acp_a_sse.
defaults:
  - override /method: acp_a
es: sse
fallback: cache  # the paper's infeasibility rule
