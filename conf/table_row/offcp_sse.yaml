# @package _global_
# Paper Table 1, row offcp_sse.
defaults:
  - override /method: offcp
cs: 8
es: sse
fallback: cache  # the paper's infeasibility rule
