"""Plots (matplotlib, :mod:`gspfk.viz.plots`), meshcat 3D scenes (:mod:`gspfk.viz.scenes`) and
workspace maps (:mod:`gspfk.viz.workspace_plots`) of the platform, under one name:
``gspfk.viz.plot_platform``, ``gspfk.viz.meshcat_static_html``, ...

matplotlib is imported inside each function and never selects a backend itself: under
``MPLBACKEND=Agg`` (set by the test configuration) nothing needs a display. meshcat is optional
(``pip install gspfk[viz]``).
"""

from __future__ import annotations

from .plots import *  # noqa: F403
from .plots import __all__ as _plots_all
from .plots import prism_layout  # noqa: F401 (public since before the split)
from .scenes import *  # noqa: F403
from .scenes import __all__ as _scenes_all
from .workspace_plots import *  # noqa: F403
from .workspace_plots import __all__ as _workspace_all

__all__ = sorted(_plots_all + _scenes_all + _workspace_all)
