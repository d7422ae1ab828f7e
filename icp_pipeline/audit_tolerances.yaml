# Tolerances of the audit's statistical comparison (icp_pipeline/audit.py).
#
# Used only when the numerics recorded in a job folder's cases differ from the auditing
# process's beyond the numerics contract (icp_pipeline/numerics.py: a different BLAS kernel
# set, glibc, package version, ...), so that bit-exact results are not to be expected. The run
# is then "statistically equivalent" when, for every metric column of cases.parquet, the 95 %
# paired t-interval of the mean per-case difference (re-executed − stored) lies inside
# ± the tolerance below.
#
# A tolerance therefore bounds how far the job's MEAN of a metric may move, in the metric's own
# unit; a single case may diverge by more (one rounding difference can change a path from then
# on). Keys are column names or fnmatch patterns (cr_tau*); a metric column without a key fails
# the audit, so that a new metric is never passed unexamined.
#
# How the values are chosen: each is at or below the resolution at which this project reports
# or decides a result, so that a move within tolerance cannot by itself change a printed digit
# that matters or a verdict:
# - analysis/claims.py decides CR equivalence at ±0.02 (MARGIN_CR) and NT non-inferiority at
#   0.3 s (MARGIN_NT);
# - docs/results/table1 prints SR, ITR, SD, PL, NT and CR to two decimals, and its rows differ
#   by 0.01-0.03 in SD and ITR, 0.1-0.3 m in PL and 0.1-0.4 s in NT;
# - physics.time_step is 0.25 s (conf/config.yaml): frame counts move in steps of 0.25 s of NT.
#
# Measured against them (the one numerics change this machine can make): 100 cases of the
# transformer predictor (humans=5 ni=1 cs=2) computed with OpenBLAS's Sandybridge kernels on
# 2 threads (no FMA; numpy imported before icp_pipeline, allow_mixed_numerics=true), then
# re-executed under the contract's Haswell kernels on 1: no case identical bit for bit, every
# outcome and counter equal, PL, SD and min_dist within 3e-6 m, CR +0.0009 [-0.0001, +0.0019]
# and cr_tau5 +0.0011 [-0.0004, +0.0026] (95 % t-intervals): the widest interval is a quarter
# of its tolerance. With the constant-velocity predictor (20 cases) both gave identical bits.

# --- SPEC §8 metrics (Table 1) -------------------------------------------------------------
success: 0.03     # SR, share of cases: 3 outcome flips per 100 cases (SR is printed to 0.01
                  # and Table 1's SR rows differ by 0.01-0.03)
collision: 0.03   # share of cases ending in a collision (the complement of SR with timeout)
timeout: 0.03     # share of cases ending by the time limit
nt: 0.1           # s: a third of claim 7's 0.3 s margin; 0.4 frames of 0.25 s on average
pl: 0.1           # m: below Table 1's 0.1-0.3 m row differences (<1 % of a 12-16 m path)
itr: 0.01         # share of frames with an intrusion (Table 1: 0.14-0.21, printed to 0.01)
sd: 0.01          # m: Table 1 prints 1.23-1.30 to 0.01 and bolds on a 0.01 difference
cr: 0.01          # share of covered predictions: half the claims' ±0.02 equivalence margin
cr_after_start: 0.01  # CR without frame 0 (CR* of the claims), as cr
cr_tau*: 0.01     # CR per prediction step tau, as cr
min_dist: 0.01    # m: closest robot-human distance, at SD's resolution

# --- counts behind the metrics -------------------------------------------------------------
t_goal: 0.4       # frames to the goal: NT's 0.1 s at 0.25 s per frame
frames: 0.4       # frames of the episode (t_goal on successful cases): as t_goal
n_intrusion: 0.5  # frames with an intrusion: ITR's 0.01 of the 40-60 frames of an episode
planning_steps: 0.2   # planning instants (PSE plans every ~4.5 frames): NT's 0.4 frames
mpc_solves: 0.4   # about two solves per planning instant: twice planning_steps
cr_pairs: 1.0     # (planning instant, human) pairs CR counts: planning_steps' 0.2 at 5 humans
infeasible_solves: 0.2  # the claims table prints infeasible solves as a share (0-12 %) of
cache_uses: 0.2         #   ~20 solves per case: 0.2 per case is 1 % of them; the cache is
cache_exhausted: 0.2    #   used when a solve is infeasible, so the same bound
fallback_uses: 0.2      #   and the fallback (cache or evasion) acts after one: the same bound
fallback_collision: 0.03  # share of cases colliding within 5 frames after a fallback: as collision
undersized: 1.0   # undersized calibration sets (15-20 per case at CS = 2): about 5 %
skipped_goal_events: 0.2  # goal changes of the humans skipped: rare, as infeasible solves
