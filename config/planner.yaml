# Named APF parameter sets (docs/planner.md). Scenarios name one with `planner: NAME`.
# Keys not given keep their defaults (mower_ctl/config/planner.py documents each).
paper_sim:        # paper sec. 3.2.1
  k_att: 15.0
  eta_rep: 20.0
  eta_edge: 35.0
  rho0_m: 2.0     # rho1 = rho0 / 2 = 1 m
  step_m: 0.05
paper_field:      # paper sec. 3.2.2
  k_att: 15.0
  eta_rep: 30.0
  eta_edge: 40.0
  rho0_m: 3.0     # rho1 = 1.5 m
  step_m: 0.1
