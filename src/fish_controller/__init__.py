"""fish_controller package."""

import fish_msgs_py.blas_threads  # noqa: F401  (one BLAS thread, before numpy loads)
