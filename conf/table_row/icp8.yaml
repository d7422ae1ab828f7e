# @package _global_
# Paper Table 1, row icp8.
defaults:
  - override /method: icp
ni: 10
cs: 8
es: pse
fallback: cache  # the paper's infeasibility rule
