# @package _global_
# Paper Table 1, row icp3.
defaults:
  - override /method: icp
ni: 3
cs: 4
es: pse
fallback: cache  # the paper's infeasibility rule
