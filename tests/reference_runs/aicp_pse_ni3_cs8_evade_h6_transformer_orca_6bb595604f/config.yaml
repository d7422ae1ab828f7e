humans: 6
ni: 3
cs: 8
es: pse
fallback: evade
alpha: 0.05
cases: 1
seed: 0
physics:
  time_step: 0.25
  robot_radius: 0.4
  human_radius: 0.4
  goal_tolerance: 0.4
  t_obs: 5
  t_pred: 5
name: reference
overwrite: false
progress: false
allow_mixed_versions: false
allow_mixed_numerics: false
shard:
  index: 0
  count: 1
limits:
  max_steps: 10000
  max_memory: 0.25
  max_calibration_episodes: 256
scenario:
  _target_: icp_pipeline.sim.CircleCrossing
  humans: 6
  circle_radius: 6.0
  v_pref_low: 0.5
  v_pref_high: 1.5
  noise_per_v_pref: 2.0
  min_separation: 1.05
  max_tries: 10000
simulator:
  time_step: 0.25
  bodies:
    _target_: icp_pipeline.sim.Bodies
    robot_radius: 0.4
    human_radius: 0.4
  goals:
    _target_: icp_pipeline.sim.GoalDynamics
    goal_shifts: false
    max_goal_shifts: 2
    shift_range: 2.0
    end_goal_changes: false
    max_end_goal_changes: 4
    circle_radius: 6.0
    noise_per_v_pref: 2.0
    min_separation: 1.05
    candidates: 16
  limits:
    _target_: icp_pipeline.sim.EpisodeLimits
    time_limit: 49.0
    goal_tolerance: 0.4
  human_model:
    _target_: icp_pipeline.sim.OrcaHumans
    neighbor_dist: 10.0
    max_neighbors: null
    time_horizon: 5.0
    safety_margin: 0.16
  _target_: icp_pipeline.sim.CrowdConfig
  robot_visible: true
predictor:
  _target_: icp_pipeline.predict.transformer.TransformerPredictor.from_checkpoint
  checkpoint: /work/main/icp_pipeline/predict/checkpoints/transformer.pt
  time_step: 0.25
  t_obs: 5
  t_pred: 5
  scenario: icp_pipeline.sim.CircleCrossing
planner:
  _target_: icp_pipeline.plan.ScpOsqpPlanner
  config:
    _target_: icp_pipeline.plan.MpcConfig
    horizon: 49
    dt: 0.25
    weights:
      _target_: icp_pipeline.plan.CostWeights
      w_goal: 1.0
      w_smooth: 5.0
      w_reg: 0.5
    limits:
      _target_: icp_pipeline.plan.MotionLimits
      v_max: 1.0
      velocity_limit: box
      polygon_sides: 16
    collision:
      _target_: icp_pipeline.plan.CollisionSettings
      robot_radius: 0.4
      human_radius: 0.4
      n_collision_steps: 5
      margin: 0.002
    solver:
      _target_: icp_pipeline.plan.SolverSettings
      feasibility_tol: 0.0001
      scp_tol: 0.001
      scp_max_iter: 20
      osqp_eps_abs: 0.0001
      osqp_eps_rel: 0.0001
      osqp_eps_rough: 0.003
      osqp_max_iter: 4000
      osqp_polishing: true
      escape_restart: true
      search_restart: true
      search_cell: 0.02
method:
  calibration:
    time_step: 0.25
    bodies:
      _target_: icp_pipeline.sim.Bodies
      robot_radius: 0.4
      human_radius: 0.4
    goals:
      _target_: icp_pipeline.sim.GoalDynamics
      goal_shifts: true
      max_goal_shifts: 2
      shift_range: 2.0
      end_goal_changes: false
      max_end_goal_changes: 4
      circle_radius: 6.0
      noise_per_v_pref: 2.0
      min_separation: 1.05
      candidates: 16
    limits:
      _target_: icp_pipeline.sim.EpisodeLimits
      time_limit: 49.0
      goal_tolerance: 0.4
    human_model:
      _target_: icp_pipeline.sim.OrcaHumans
      neighbor_dist: 10.0
      max_neighbors: null
      time_horizon: 5.0
      safety_margin: 0.16
    _target_: icp_pipeline.methods.CalibrationSimulator
    stride: 3
    horizon: null
  _target_: icp_pipeline.methods.Aicp
  _partial_: true
  es: pse
  fallback: evade
  dt: 0.25
  ni: 3
  cs: 8
  alpha: 0.05
  undersized: max
  human_goals: 'true'
  v_pref_range:
  - 0.5
  - 1.5
  robot_visible: true
  robot_in_predictor: true
  windows: matched
  correction: offset
  gamma: 0.01
  gamma_start: 0.1
  aggregation: max
  bound_speed: 1.5
  theta_min: 0.0
  feedback_from: 0
  relax: correction
record: {}
choices:
  scenario: circle_crossing
  simulator: orca
  predictor: transformer
  planner: scp_osqp
  method: aicp
