# @package _global_
# Paper Table 1, row acp_w_sse.
defaults:
  - override /method: acp_w
es: sse
fallback: cache  # the paper's infeasibility rule
