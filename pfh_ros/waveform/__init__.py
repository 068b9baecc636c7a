"""The paper's waveform generator and voltage amplifier, pure (no rclpy).

- :mod:`~pfh_ros.waveform.shapes`: the waveform shapes and the drive they give at the stack.
- :mod:`~pfh_ros.waveform.generator`: the generator waveform_node runs (phase-continuous
  changes, sweeps).
"""
