# @package _global_
# Paper Table 1, row icp4.
defaults:
  - override /method: icp
ni: 3
cs: 16
es: pse
fallback: cache  # the paper's infeasibility rule
