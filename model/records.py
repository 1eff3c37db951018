"""Output records of the accelerator: the layout of one AXI4-Stream beat, and its decoding.

Each keypoint leaves the core as one beat of :data:`BEAT_BITS` bits (``tlast = 0``); after the
frame's last keypoint one footer beat follows with ``tlast = 1``. Fields are little-endian bit
ranges of ``tdata`` (bit 0 first), fixed for every configuration so that software can decode
any core:

keypoint (``tlast = 0``)
    ``descriptor`` 0..255 (bit k = pair k: byte k // 8, bit k % 8, OpenCV's order),
    ``x`` 256..271, ``y`` 272..287, ``score`` 288..303, ``angle_bin`` 304..319,
    ``strong`` 320, ``level`` 321..323, 324..327 zero.
level footer (``tlast = 0``, bit 327 set; only in a core of more than one level)
    the counts of one level, ``level`` 321..323 and, at the footer's bit ranges, ``keypoints``,
    ``strong``, ``weak``, ``candidates``, ``overflow`` and ``dropped`` of that level alone
    (``errors`` 0); the rest zero.
footer (``tlast = 1``)
    ``keypoints`` 0..31, ``strong`` 32..63, ``weak`` 64..95, ``candidates`` 96..127,
    ``overflow`` 128..159, ``errors`` 160..175, ``dropped`` 176..207, the rest zero.

With more than one level a frame is its records (the model's order across levels,
``orbacc.model.pipeline``), then one level footer per level in level order, then the footer of
the whole frame, which counts over all levels. :func:`decode` gives the level footers' counts
as the footer keys ``level<l>_<count>`` (``orbacc.model.pipeline.level_key``), so that a
decoded frame equals the model's :class:`~orbacc.model.pipeline.Features` footer.

``errors`` bits: :data:`ERRORS`.
"""

import numpy as np

from .pipeline import level_key

__all__ = ["BEAT_BITS", "KEYPOINT_FIELDS", "FOOTER_FIELDS", "ERRORS",
           "LEVEL_FOOTER_BIT", "LEVEL_FOOTER_FIELDS", "encode_keypoint", "encode_footer",
           "encode_level_footer", "is_level_footer", "decode"]

BEAT_BITS = 328

#: name -> (first bit, width)
KEYPOINT_FIELDS = {"descriptor": (0, 256), "x": (256, 16), "y": (272, 16), "score": (288, 16),
                   "angle_bin": (304, 16), "strong": (320, 1), "level": (321, 3)}
FOOTER_FIELDS = {"keypoints": (0, 32), "strong": (32, 32), "weak": (64, 32),
                 "candidates": (96, 32), "overflow": (128, 32), "errors": (160, 16),
                 "dropped": (176, 32)}

#: The bit that marks a level footer (a ``tlast = 0`` beat that is not a keypoint).
LEVEL_FOOTER_BIT = 327
#: The counts a level footer carries, at the footer's bit ranges (``orbacc.model.pipeline``'s
#: ``LEVEL_COUNTS``), and its level at the keypoint's.
LEVEL_FOOTER_FIELDS = {k: FOOTER_FIELDS[k] for k in ("keypoints", "strong", "weak", "candidates",
                                                     "overflow", "dropped")}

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


def encode_level_footer(level, counts):
    """Return the ``tdata`` integer of the level footer of ``level`` (a mapping with
    :data:`LEVEL_FOOTER_FIELDS` keys)."""
    fields = dict(LEVEL_FOOTER_FIELDS, level=KEYPOINT_FIELDS["level"])
    return _pack(fields, dict(counts, level=level)) | 1 << LEVEL_FOOTER_BIT


def is_level_footer(word):
    """Whether the ``tlast = 0`` beat ``word`` is a level footer rather than a keypoint."""
    return bool(int(word) >> LEVEL_FOOTER_BIT & 1)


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
    keypoints, levels = [], {}
    for word, _ in beats[:-1]:
        if is_level_footer(word):
            lo, w = KEYPOINT_FIELDS["level"]
            lv = (int(word) >> lo) & ((1 << w) - 1)
            if lv in levels:
                raise ValueError(f"a frame must have one level footer per level, not two of "
                                 f"level {lv}")
            levels[lv] = {level_key(lv, k): (int(word) >> b) & ((1 << n) - 1)
                          for k, (b, n) in LEVEL_FOOTER_FIELDS.items()}
            continue
        f = {k: (int(word) >> lo) & ((1 << w) - 1) for k, (lo, w) in KEYPOINT_FIELDS.items()}
        f["descriptor"] = f["descriptor"].to_bytes(32, "little").hex()
        f["strong"] = bool(f["strong"])
        keypoints.append(f)
    word = int(beats[-1][0])
    footer = {k: (word >> lo) & ((1 << w) - 1) for k, (lo, w) in FOOTER_FIELDS.items()}
    for lv in sorted(levels):
        footer.update(levels[lv])
    return keypoints, footer
