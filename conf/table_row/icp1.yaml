# @package _global_
# Paper Table 1, row icp1.
defaults:
  - override /method: icp
ni: 3
cs: 8
es: pse
fallback: cache  # the paper's infeasibility rule
