format: jb-book
root: intro
parts:
  - caption: Getting started
    chapters:
      - file: usage
      - file: your_platform
  - caption: The course
    chapters:
      - file: notebooks/01_geometry_and_inverse_kinematics
      - file: notebooks/02_differentiable_kinematics
      - file: notebooks/03_graph_geometric_message
      - file: notebooks/04_rotation_representations
      - file: notebooks/05_mlp_baselines
      - file: notebooks/06_gct_fkp
      - file: authors_code
      - file: notebooks/07_ablations_and_representations
      - file: notebooks/08_newton_raphson_refinement
      - file: notebooks/09_beyond_the_paper
      - file: notebooks/10_calibration
      - file: notebooks/11_one_network_any_platform
      - file: notebooks/12_your_platform
  - caption: Results
    chapters:
      - file: results/exact_fk
      - file: results/assembly_modes
      - file: results/learned_fk
      - file: results/recipes
      - file: results/ablations
      - file: results/any_platform
      - file: results/calibration
  - caption: Reference
    chapters:
      - file: api
