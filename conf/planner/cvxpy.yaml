name: cvxpy
velocity_limit: box
horizon: 49
