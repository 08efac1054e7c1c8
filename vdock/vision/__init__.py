"""vdock.vision"""
