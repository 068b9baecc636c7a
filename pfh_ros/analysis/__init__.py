"""What an experiment shows, pure (no rclpy).

- :mod:`~pfh_ros.analysis.summary`: the paper's Table 3 of any voltage and displacements.
- :mod:`~pfh_ros.analysis.recording`: the signals of a recorded bag, its Table 3 and Fig. 3.
- :mod:`~pfh_ros.analysis.plots`: Fig. 2, Fig. 3, hysteresis loops and Bode diagrams.
"""
