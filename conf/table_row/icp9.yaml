# @package _global_
# Paper Table 1, row icp9.
defaults:
  - override /method: icp
ni: 3
cs: 8
es: sse
fallback: cache  # the paper's infeasibility rule
