"""How the accelerator turns a stream of input beats into frames (the model of ``hw/video.py``).

A beat is ``(pixel, tuser, tlast)``; with ``P = config.pixels_per_clock`` pixels per clock,
``pixel`` holds the P pixels of one line side by side, lane ``p`` in bits ``8p .. 8p + 7``
(lane 0 the leftmost), and a line is ``width / P`` beats: the rules below count beats (a
"pixel" of them is a beat of P). The rules, which the footer's ``errors`` bits report
(``orbacc.model.records.ERRORS``):

* A frame starts with a beat whose ``tuser`` is 1 and has ``height`` lines of ``width``
  pixels, each line ending with ``tlast``.
* **Short or long line** (``tlast`` before the last pixel of a line, or missing on it): bit 0.
  The pixels received so far are kept, the rest of the frame is zero, and the beats that follow,
  up to the next start of frame, are dropped.
* ``tlast`` missing on the last pixel of the frame: bit 0; nothing else changes.
* ``tlast`` on the start-of-frame beat ends a line of one beat: a short line (bit 0), as
  above (``width / P >= 8``).
* The run-time thresholds of a frame are those on the core's ports in the cycle its
  start-of-frame beat is accepted, also when that beat is an early start that waits while the
  frame before it is padded (the model takes them as the configuration's fields).
* **Early start of frame** (``tuser`` before the frame is complete): bit 1. The frame is
  completed with zeros and the start-of-frame beat begins the next frame.
* **Beats outside a frame** (before the first start of frame, or extra lines after a complete
  frame) are dropped and set bit 2 of the *next* frame, since they arrive after the footer of
  the frame before them.

Every frame the core starts is completed and gets a footer; a stream that ends inside a frame
leaves that frame pending (no footer), which :func:`frames` reports as ``complete=False``.
"""

import dataclasses

import numpy as np

__all__ = ["Frame", "frames", "beats_of", "pack_lanes"]


@dataclasses.dataclass
class Frame:
    """One frame as the core sees it: the pixels (zero where padded) and the error flags."""

    image: np.ndarray
    errors: int
    complete: bool = True


def pack_lanes(pixels, lanes):
    """The beats' words of a flat run of pixels, ``lanes`` a beat, lane 0 (the leftmost) in
    the low byte: a numpy array of uint64 (the pixels themselves at one lane)."""
    pixels = np.asarray(pixels)
    if lanes == 1:
        return pixels
    words = pixels.reshape(-1, lanes).astype(np.uint64) << (8 * np.arange(lanes, dtype=np.uint64))
    return words.sum(axis=1, dtype=np.uint64)


def beats_of(image, lanes=1):
    """Return the well-formed beats of one frame: ``[(pixel, tuser, tlast), ...]``, with
    ``lanes`` pixels per beat (lane 0, the leftmost, in the low byte)."""
    h, w = image.shape
    if lanes == 1:
        return [(int(p), int(i == 0), int(i % w == w - 1)) for i, p in enumerate(image.ravel())]
    if w % lanes:
        raise ValueError(f"Image width must be a multiple of {lanes} lanes, not {w}")
    per_line = w // lanes
    return [(int(v), int(i == 0), int(i % per_line == per_line - 1))
            for i, v in enumerate(pack_lanes(image.ravel(), lanes))]


def frames(beats, config):
    """Return the frames the core makes of a stream of beats.

    Parameters
    ----------
    beats : iterable of (pixel, tuser, tlast)
    config : OrbConfig

    Returns
    -------
    list of Frame
    """
    w, h = config.width, config.height
    lanes = config.pixels_per_clock
    w //= lanes                                          # beats per line
    out = []
    errors = 0
    discard = False
    image = None
    i = 0

    def finish():
        nonlocal image, errors
        out.append(Frame(image, errors))
        image, errors = None, 0

    for pixel, tuser, tlast in beats:
        if image is not None and tuser:
            errors |= 2                                  # early start of frame: pad, restart
            finish()
        if image is None:
            if not tuser:
                if not discard:
                    errors |= 4
                continue
            image, i, discard = np.zeros((h, w * lanes), np.uint8), 0, False
        y, x = divmod(i, w)
        for lane in range(lanes):
            image[y, x * lanes + lane] = (pixel >> (8 * lane)) & 0xFF
        i += 1
        if i == w * h:
            if not tlast:
                errors |= 1
            finish()
        elif bool(tlast) != (x == w - 1):
            errors |= 1                                  # short or long line: pad, then drop
            discard = True
            finish()
    if image is not None:
        out.append(Frame(image, errors, complete=False))
    return out
