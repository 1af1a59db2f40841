"""The ROS 2 nodes: thin rclpy wrappers around one block each (docs/architecture.md).

The only package that imports rclpy besides the orchestrator in launch_scripts.
"""

import fish_msgs_py.blas_threads  # noqa: F401  (one BLAS thread, before numpy loads)
