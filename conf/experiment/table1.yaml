# @package _global_
# Paper Table 1 (SPEC §9): 10 humans, 100 cases, all 16 rows. Run with
#   python -m icp_pipeline -m experiment=table1
defaults:
  - override /launcher: joblib
  - override /record: none
name: table1
humans: 10
cases: 100

# Rows longest first (ICP SSE ~35 s of CPU, CS = 64 ~27 s, ..., ORCA ~1 s on this machine), so that
# two workers taking the next row when free end together; the tables keep the paper's order.
hydra:
  sweeper:
    params:
      table_row: icp9,icp6,icp8,icp5,icp4,acp_a_sse,acp_w_sse,icp1,offcp_sse,icp3,icp2,acp_w_pse,acp_a_pse,icp7,offcp_pse,orca
