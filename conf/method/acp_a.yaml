name: acp_a
aggregation: mean
gamma: 0.05
alpha: ${alpha}
window: 30            # frames of scores kept (7.5 s)
es: ${es}
