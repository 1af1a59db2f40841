"""One BLAS thread per process, set before numpy loads (imported first by every package).

The matrices of this project are small (the largest is the MPC's condensed QP, 300 x 61), so
BLAS threads gain nothing and only fight the other nodes for the cores: on the 2-core machine
two MPC runs side by side with OpenBLAS's default 2 threads each took 7.9 ms a control step
(28 % of the steps over the 10 ms period), against 2.4 ms (0.1 %) with one thread each
(docs/baselines.md, "Solve time"). A value the user sets in the environment wins; numpy
already imported before this module keeps its threads.
"""

from __future__ import annotations

import os

#: The thread-count variables of OpenBLAS (numpy's and scipy's wheels), OpenMP and MKL.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

for _name in BLAS_THREAD_VARIABLES:
    os.environ.setdefault(_name, "1")
