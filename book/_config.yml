# Jupyter Book 1.x (Sphinx). Build:  GSPFK_FAST=1 jupyter-book build book/   (fast figures, ~1 min)
#                              or:  jupyter-book build book/                 (full-size runs, hours on a CPU)
# Every figure in the book is produced by executing the notebooks; each notebook seeds its own generators.
title: "gspfk: learned forward kinematics of the Gough-Stewart platform"
author: gspfk developers
execute:
  execute_notebooks: force
  timeout: 1800
  allow_errors: false
only_build_toc_files: true
exclude_patterns: ["_build", "**.ipynb_checkpoints"]
sphinx:
  config:
    html_show_copyright: false
