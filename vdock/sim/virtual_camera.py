"""The paper's virtual camera, as the simulator uses it.

The camera model itself lives in :mod:`vdock.camera_model`, below control and
sim, since control (the entrance pose estimate) needs it too; this module keeps
the sim-side name.
"""

from vdock.camera_model import VirtualCamera

__all__ = ["VirtualCamera"]
