"""The vehicle service: one process per obstacle vehicle, on its own SensorFrame (``python -m services.iov``)."""
