# @package _global_
# Paper Table 1, row orca.
defaults:
  - override /method: orca
es: pse
