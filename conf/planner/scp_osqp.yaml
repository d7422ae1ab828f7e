name: scp_osqp
velocity_limit: box   # box | norm (inscribed polygon)
horizon: 49
