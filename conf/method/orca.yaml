name: orca
max_speed: 1.0
