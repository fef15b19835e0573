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
  extra_extensions:
    - sphinx.ext.autodoc
    - sphinx.ext.napoleon
    - sphinx.ext.viewcode
    # MathJax from the package instead of a CDN: the book's equations render offline
    - sphinx-mathjax-offline
  config:
    html_show_copyright: false
    add_module_names: false
    autodoc_member_order: bysource
    autodoc_typehints: description
    napoleon_google_docstring: true
    napoleon_numpy_docstring: false
    napoleon_use_ivar: true
    # No network at build time, so no intersphinx: external types are left unlinked.
    nitpick_ignore_regex:
      - [py:class, "(torch|numpy|np|pathlib|os|collections|typing|nn|concurrent)\\..*"]
      - [py:class, "(Module|Path|Tensor|Generator|NamedTuple)"]
      - [py:obj, "(torch|numpy|np)\\..*"]
