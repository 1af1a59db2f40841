"""The system layer: scenarios, the assembly of the blocks, the pure closed loop, bags, metrics.

Above the numerics (fish_plant, fish_observer, fish_controller) and the contract
(fish_msgs_py); below the nodes (fish_nodes) and the command lines (launch_scripts). No rclpy
(docs/architecture.md).
"""

import fish_msgs_py.blas_threads  # noqa: F401  (one BLAS thread, before numpy loads)
