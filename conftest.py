"""Root pytest configuration: fast mode, a headless matplotlib backend, and notebooks in every run.

Set here (not only in .ci/run) so that ``pytest`` run by hand behaves like CI; nbval kernels
inherit the environment, so notebooks see GSPFK_FAST too.

Plain ``pytest`` collects the notebooks (``testpaths`` names them) as if ``--nbval-lax`` had been
given, and the users' ``pytest --nbval notebooks/`` works too: the notebooks are stored without
outputs, so there is nothing to compare and nbval runs in lax mode either way (a cell marked
``# NBVAL_CHECK_OUTPUT`` would still be compared). The kernel is the running interpreter
(``--nbval-current-env``) unless ``--nbval-kernel-name`` says otherwise.
"""

import os

os.environ.setdefault("GSPFK_FAST", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
# The long jobs' default thread count follows the machine's load (gspfk.settings.default_threads), and
# float results depend on the thread count: pinned, so that two runs in a test agree bit for bit.
os.environ.setdefault("GSPFK_THREADS", str(os.cpu_count() or 1))


def pytest_configure(config):
    opt = config.option
    if hasattr(opt, "nbval_lax"):  # nbval is installed
        opt.nbval_lax = True
        if not getattr(opt, "nbval_kernel_name", None):
            opt.nbval_current_env = True
