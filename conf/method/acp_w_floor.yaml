# ACP-W with a floor under δ (issue 26): the worst-human update as ACP-W's, but δ never drops
# below α/5, so the radius stays the ⌈(n+1)(1−δ)⌉-th score of the window (n ≥ 100 with the
# offline padding) instead of saturating at its largest score. A variant beside ACP-W, which
# stays as the paper writes it.
defaults:
  - acp_w
  - _self_
delta_min: 0.01
