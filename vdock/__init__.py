"""vdock: visual-servoing docking of a child robot into its mother robot's station."""

__version__ = "0.1.0"
