# @package _global_
# Paper Table 1, row icp2.
defaults:
  - override /method: icp
ni: 3
cs: 2
es: pse
fallback: cache  # the paper's infeasibility rule
