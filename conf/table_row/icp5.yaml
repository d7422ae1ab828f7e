# @package _global_
# Paper Table 1, row icp5.
defaults:
  - override /method: icp
ni: 3
cs: 32
es: pse
fallback: cache  # the paper's infeasibility rule
