"""vdock.drivers"""
