"""Output records of the accelerator: the layout of one AXI4-Stream beat, and its decoding.

Each keypoint leaves the core as one beat of :data:`BEAT_BITS` bits (``tlast = 0``); after the
frame's last keypoint one footer beat follows with ``tlast = 1``. Fields are little-endian bit
ranges of ``tdata`` (bit 0 first), fixed for every configuration so that software can decode
any core:

keypoint (``tlast = 0``)
    ``descriptor`` 0..255 (bit k = pair k: byte k // 8, bit k % 8, OpenCV's order),
    ``x`` 256..271, ``y`` 272..287, ``score`` 288..303, ``angle_bin`` 304..319,
    ``strong`` 320, ``level`` 321..323, 324..327 zero.
footer (``tlast = 1``)
    ``keypoints`` 0..31, ``strong`` 32..63, ``weak`` 64..95, ``candidates`` 96..127,
    ``overflow`` 128..159, ``errors`` 160..175, ``dropped`` 176..207, the rest zero.

``errors`` bits: :data:`ERRORS`.
"""

import numpy as np

__all__ = ["BEAT_BITS", "KEYPOINT_FIELDS", "FOOTER_FIELDS", "ERRORS",
           "encode_keypoint", "encode_footer", "decode"]

BEAT_BITS = 328

#: name -> (first bit, width)
KEYPOINT_FIELDS = {"descriptor": (0, 256), "x": (256, 16), "y": (272, 16), "score": (288, 16),
                   "angle_bin": (304, 16), "strong": (320, 1), "level": (321, 3)}
FOOTER_FIELDS = {"keypoints": (0, 32), "strong": (32, 32), "weak": (64, 32),
                 "candidates": (96, 32), "overflow": (128, 32), "errors": (160, 16),
                 "dropped": (176, 32)}

#: Footer error flags: bit -> meaning.
ERRORS = {0: "a line did not end with tlast after width pixels (short or long line)",
          1: "start of frame (tuser) before the frame was complete",
          2: "pixels before the first start of frame were dropped"}


def _pack(fields, values):
    word = 0
    for name, (lo, width) in fields.items():
        v = int(values[name])
        if not 0 <= v < 1 << width:
            raise ValueError(f"{name} must fit in {width} bits, not {v}")
        word |= v << lo
    return word


def encode_keypoint(x, y, score, angle_bin, strong, level, descriptor):
    """Return the ``tdata`` integer of one keypoint record (descriptor: 32 bytes)."""
    d = int.from_bytes(np.frombuffer(bytes(descriptor), np.uint8).tobytes(), "little")
    return _pack(KEYPOINT_FIELDS, dict(descriptor=d, x=x, y=y, score=score, angle_bin=angle_bin,
                                       strong=int(bool(strong)), level=level))


def encode_footer(footer):
    """Return the ``tdata`` integer of a footer (a mapping with :data:`FOOTER_FIELDS` keys)."""
    return _pack(FOOTER_FIELDS, footer)


def decode(beats):
    """Decode ``(tdata, tlast)`` beats of one frame into (keypoint dicts, footer dict).

    Keypoint dicts have the JSON schema's keys, the descriptor as 64 hex characters.

    Raises
    ------
    ValueError
        If the beats do not end with exactly one footer.
    """
    beats = list(beats)
    if not beats or not beats[-1][1] or any(last for _, last in beats[:-1]):
        raise ValueError("a frame must end with exactly one footer beat (tlast)")
    keypoints = []
    for word, _ in beats[:-1]:
        f = {k: (int(word) >> lo) & ((1 << w) - 1) for k, (lo, w) in KEYPOINT_FIELDS.items()}
        f["descriptor"] = f["descriptor"].to_bytes(32, "little").hex()
        f["strong"] = bool(f["strong"])
        keypoints.append(f)
    word = int(beats[-1][0])
    footer = {k: (word >> lo) & ((1 << w) - 1) for k, (lo, w) in FOOTER_FIELDS.items()}
    return keypoints, footer
