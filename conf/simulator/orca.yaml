# The humans of the test crowd (the methods' internal calibration simulator is always ORCA).
name: orca
human_model: orca
goal_shifts: false
end_goal_changes: false
