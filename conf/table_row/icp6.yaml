# @package _global_
# Paper Table 1, row icp6.
defaults:
  - override /method: icp
ni: 3
cs: 64
es: pse
fallback: cache  # the paper's infeasibility rule
