name: circle_crossing
humans: ${humans}
circle_radius: 6.0
v_pref_low: 0.5
v_pref_high: 1.5
