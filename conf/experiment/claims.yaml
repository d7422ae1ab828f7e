# @package _global_
# The paper's claims under test (docs/results/claims.md, issues 11 and 12): every row of
# conf/claim_row in every regime, predictor {cv, transformer} x test crowd {ORCA, ORCA with the
# calibration's goal shifts and end-goal changes, social force}; 100 paired cases (10 humans,
# PSE; 5 and 20 humans in the rows that need them), and a dense regime (issue 26): the 10-human
# rows at 20 humans with the transformer on ORCA crowds. Run with
#   python -m icp_pipeline -m experiment=claims
#   python -m icp_pipeline -m experiment=claims predictor=transformer simulator=orca humans=20 \
#     claim_row=icp,icp_blind,icp_blind_masked,offcp,offcp_masked,acp_a,acp_w,nominal,icp_cs2,icp_ni1,icp_ni10,icp_cs64,orca
# then python -m icp_pipeline.analysis runs/claims --out docs/results/claims --only claims
# (or `make results`). The ORCA robot ignores the predictor: its two regimes share a job folder.
defaults:
  - override /launcher: joblib
  - override /record: none
name: claims
cases: 100
es: pse
fallback: cache  # the paper's infeasibility rule (the fallback study compares it with evade)
progress: false

hydra:
  sweeper:
    params:
      predictor: cv,transformer
      simulator: orca,orca_noisy,social_force
      claim_row: icp,icp_blind,icp_blind_masked,offcp,offcp_masked,acp_a,acp_w,nominal,icp_h5,icp_h20,acp_w_h5,icp_cs2,icp_ni1,icp_ni10,icp_cs64,orca
