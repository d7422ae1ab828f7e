name: acp_a
aggregation: mean
gamma: 0.05
alpha: ${alpha}
window: 30
# A miss against a radius computed from no scores (radius 0 early on) updates δ: true is
# SPEC §6 read literally; false leaves δ alone for those (see methods/acp.py).
uncalibrated_update: true            # frames of scores kept (7.5 s)
es: ${es}
