# Social-force humans: ICP's internal ORCA simulator is then wrong about the crowd.
name: social_force
human_model: social_force
goal_shifts: false
end_goal_changes: false
