"""Sensor models: IMU, GNSS, barometric and radar altimeters."""
