name: acp_w
aggregation: max
gamma: 0.01
alpha: ${alpha}
window: 30
# A miss against a radius computed from no scores (radius 0 early on) updates δ: true is
# SPEC §6 read literally; false leaves δ alone for those (see methods/acp.py).
uncalibrated_update: true
es: ${es}
