format: jb-book
root: intro
chapters:
  - file: notebooks/01_geometry_and_inverse_kinematics
  - file: notebooks/02_graph_geometric_message
  - file: notebooks/03_rotation_representations
  - file: notebooks/04_mlp_baselines
  - file: notebooks/05_gct_fkp
  - file: notebooks/06_ablations_and_representations
  - file: notebooks/07_newton_raphson_refinement
  - file: notebooks/08_beyond_the_paper
  - file: notebooks/09_calibration
  - file: api
