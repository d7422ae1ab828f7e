# @package _global_
# Paper Table 1, row icp7.
defaults:
  - override /method: icp
ni: 1
cs: 8
es: pse
fallback: cache  # the paper's infeasibility rule
