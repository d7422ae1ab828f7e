name: acp_w
aggregation: max
gamma: 0.01
alpha: ${alpha}
window: 30
es: ${es}
