name: icp
ni: ${ni}
cs: ${cs}
alpha: ${alpha}
es: ${es}
undersized: max       # rank above n: max (largest score, counted) | inf
human_goals: "true"   # calibration simulator knows the humans' goals: "true" | inferred
