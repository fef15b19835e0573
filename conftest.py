"""Root pytest configuration: fast mode for notebooks and a headless matplotlib backend.

Set here (not only in .ci/run) so that ``pytest`` run by hand behaves like CI; nbval kernels
inherit the environment, so notebooks see GSPFK_FAST too.
"""

import os

os.environ.setdefault("GSPFK_FAST", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
