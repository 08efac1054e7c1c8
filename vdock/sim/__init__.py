"""vdock.sim"""
