"""orbacc.model: configuration, bit-exact golden model, floating-point reference.

Stages (one module each, named like the hardware components): ``fast``, ``nms``, ``cells``,
``moments``, ``cordic``, ``gaussian``, ``brief``; ``pipeline`` chains them.
"""

from .config import ConfigError, OrbConfig
from .pipeline import Features, extract

__all__ = ["OrbConfig", "ConfigError", "Features", "extract"]
