"""vdock.calibration"""
