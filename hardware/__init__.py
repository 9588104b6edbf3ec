"""Serial ports, pan/tilt devices and cameras. Nothing here imports ``mmv.calibration``."""
