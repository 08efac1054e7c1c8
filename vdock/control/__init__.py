"""vdock.control"""
