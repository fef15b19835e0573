"""The report wing, the top of the house: ``gspfk reproduce`` and what it prints.

* :mod:`~gspfk.report.reproduce`: the paper's Tables 3-7 and Figs. 6-8, ours beside the paper's,
  as resumable steps;
* :mod:`~gspfk.report.render`: their Markdown and HTML;
* :mod:`~gspfk.report.ablations`: the ablation record and its statistics (intervals, verdicts);
* :mod:`~gspfk.report.platform_study`: the "one network, any platform" study's record.

(The entry point is ``gspfk.report.reproduce.reproduce``: the module keeps its name here.)
"""

from .reproduce import REPRODUCE_PRESETS, ReproducePreset

__all__ = ["REPRODUCE_PRESETS", "ReproducePreset"]
