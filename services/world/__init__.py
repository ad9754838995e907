"""The world service: clock, kinematics, sensors, ground truth and metrics (``python -m services.world``)."""
