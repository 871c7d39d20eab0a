"""Command-line tools of the analysis package (console scripts declared in pyproject.toml)."""

from fsm_msgs_py.commandline import one_blas_thread

one_blas_thread()  # before numpy: the tools import it next (see the function)
