"""orbacc.model: configuration, bit-exact golden model, floating-point reference.

Stages (one module each, named like the hardware components): ``fast``, ``nms``, ``cells``,
``moments``, ``cordic``, ``gaussian``, ``brief``; ``pipeline`` chains them. Host side: ``orb``
(:class:`ORB`, ``cv2.ORB``'s calls over any backend) and ``distribution`` (feature budgets).
"""

from .config import ConfigError, OrbConfig
from .orb import ORB
from .pipeline import Features, extract

__all__ = ["OrbConfig", "ConfigError", "Features", "extract", "ORB"]
