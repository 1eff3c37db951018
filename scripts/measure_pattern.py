"""Measure the 256 BRIEF test point pairs of OpenCV's ORB as a black box.

Method
------
ORB's steered BRIEF descriptor at angle 0 compares the (Gaussian-blurred)
image at 256 point pairs ``(p1, p2)`` around the keypoint: bit ``i`` of byte
``j`` (LSB first) is set when ``I(p1) < I(p2)`` for pair ``k = 8*j + i``.

On a constant image every comparison is false, so the descriptor is all
zeros.  Raising a single pixel at offset ``(dx, dy)`` from the keypoint makes
``I(p2) > I(p1)`` exactly for the pairs whose *second* point is there, so
those bits turn on.  Lowering the pixel instead turns on the bits whose
*first* point is there.  Scanning every offset within +-15 pixels
(:data:`SCAN_RADIUS`) therefore recovers every pair, and each of the 256 bits
must be found exactly once as a first point and exactly once as a second
point.

The measurement goes only through :meth:`cv2.ORB.compute` on a
``IMAGE_SIZE`` square image of value :data:`BASE` with one keypoint at
:data:`CENTER` (size 31, octave 0, angle 0); ``compute`` keeps the given
angle and takes the pyramid level from ``keypoint.octave``.  The keypoint is
far from the ``edgeThreshold`` = 31 border that ORB filters.

Amplitude
---------
ORB blurs the image (7x7 Gaussian, sigma 2) before sampling, which spreads a
single-pixel step over its neighbours.  The amplitude :data:`AMPLITUDE` is
chosen so that after the blur, rounded back to 8 bits, *only* the perturbed
pixel differs from the background: large enough that the centre tap
(weight about 0.0467) moves the centre pixel by one level, small enough that
the largest off-centre tap (about 0.0412) does not move its neighbours.  On
base 128 this holds for amplitudes 11 and 12; 11 has the larger worst-case
margin to the rounding threshold (centre 0.514, neighbours 0.453).
:func:`check_amplitude_localised` verifies it, raising and lowering, with
``cv2.GaussianBlur`` on uint8 and with float64 and float32 separable blurs
rounded to nearest, so the result does not depend on which of those
implementations ORB uses internally.

Coordinates are ``(x right, y down)`` relative to the keypoint (OpenCV
convention).  Run ``python scripts/measure_pattern.py`` to (re)write
``model/data/brief_pattern.json`` or ``--check`` to compare with it.
"""

import argparse
import datetime
import json
import sys
from pathlib import Path

import cv2
import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUTPUT = Path("model/data/brief_pattern.json")

N_PAIRS = 256
BASE = 128
AMPLITUDE = 11
SCAN_RADIUS = 15
IMAGE_SIZE = 160
CENTER = (80, 80)
PATCH_SIZE = 31
BLUR_KSIZE = 7
BLUR_SIGMA = 2.0

METHOD = (
    "Black-box measurement through cv2.ORB.compute: constant image of value "
    f"{BASE}, {IMAGE_SIZE}x{IMAGE_SIZE}, one keypoint at {CENTER} with angle 0, "
    f"size {PATCH_SIZE}, octave 0. Each pixel within +-{SCAN_RADIUS} of the "
    f"keypoint is raised (lowered) by {AMPLITUDE}, an amplitude that survives "
    "the 7x7 sigma-2 Gaussian blur at that pixel only; the descriptor bits "
    "that turn on have their second (first) point there. Bit i of byte j is "
    "pair 8*j+i, set when I(p1) < I(p2). Coordinates (x right, y down) "
    "relative to the keypoint."
)


def make_orb():
    """Create the ORB instance used for the measurement.

    Returns
    -------
    cv2.ORB
        Single-level ORB with edge threshold and patch size 31 and ``WTA_K=2``.
    """
    return cv2.ORB_create(
        nfeatures=500,
        scaleFactor=1.2,
        nlevels=1,
        edgeThreshold=31,
        firstLevel=0,
        WTA_K=2,
        scoreType=cv2.ORB_FAST_SCORE,
        patchSize=PATCH_SIZE,
    )


def candidate_blurs(img):
    """Blur an 8-bit image with each candidate implementation of ORB's blur.

    Parameters
    ----------
    img : numpy.ndarray
        2-D uint8 image.

    Returns
    -------
    dict of str to numpy.ndarray
        Blurred images (uint8) keyed by a short name: ``cv2.GaussianBlur`` on
        uint8, and float64 and float32 separable blurs with
        ``cv2.getGaussianKernel(7, 2)`` rounded to nearest.  All use
        ``BORDER_REFLECT_101``.
    """
    kernel = cv2.getGaussianKernel(BLUR_KSIZE, BLUR_SIGMA)
    border = cv2.BORDER_REFLECT_101
    blurs = {
        "GaussianBlur_uint8": cv2.GaussianBlur(
            img, (BLUR_KSIZE, BLUR_KSIZE), BLUR_SIGMA, borderType=border
        )
    }
    for name, depth, dtype in (
        ("separable_float64", cv2.CV_64F, np.float64),
        ("separable_float32", cv2.CV_32F, np.float32),
    ):
        k = kernel.astype(dtype)
        blurred = cv2.sepFilter2D(img.astype(dtype), depth, k, k, borderType=border)
        blurs[name] = np.rint(blurred).astype(np.uint8)
    return blurs


def check_amplitude_localised(base=BASE, amplitude=AMPLITUDE):
    """Check that a single-pixel step survives every candidate blur locally.

    Parameters
    ----------
    base : int, optional
        Background grey level.
    amplitude : int, optional
        Magnitude of the single-pixel step, applied both up and down.

    Raises
    ------
    RuntimeError
        If, for some sign and candidate blur, the blurred perturbed image
        differs from the blurred background anywhere but at the perturbed
        pixel, or not at the perturbed pixel.
    """
    size = 2 * BLUR_KSIZE + 1
    centre = size // 2
    expected = np.zeros((size, size), dtype=bool)
    expected[centre, centre] = True
    for sign in (+1, -1):
        img = np.full((size, size), base, dtype=np.uint8)
        img[centre, centre] = base + sign * amplitude
        for name, blurred in candidate_blurs(img).items():
            changed = blurred != base
            if not np.array_equal(changed, expected):
                raise RuntimeError(
                    f"amplitude {sign * amplitude:+d} on base {base} is not localised "
                    f"by {name}: {int(changed.sum())} pixels changed, expected only "
                    "the centre"
                )


def _descriptor_bits(orb, img, keypoint):
    """Compute the 256 descriptor bits of one keypoint.

    Parameters
    ----------
    orb : cv2.ORB
        ORB instance.
    img : numpy.ndarray
        uint8 image.
    keypoint : cv2.KeyPoint
        Keypoint to describe.

    Returns
    -------
    numpy.ndarray
        Bool array of 256 bits, index ``8*byte + bit`` (LSB first).

    Raises
    ------
    RuntimeError
        If ORB drops the keypoint or changes its angle.
    """
    kps, desc = orb.compute(img, [keypoint])
    if len(kps) != 1 or desc is None or kps[0].angle != keypoint.angle:
        raise RuntimeError("cv2.ORB.compute dropped or re-oriented the keypoint")
    return np.unpackbits(desc[0], bitorder="little").astype(bool)


def measure():
    """Measure ORB's BRIEF point pairs through ``cv2.ORB.compute``.

    Returns
    -------
    numpy.ndarray
        Shape (256, 4), int: rows ``[x1, y1, x2, y2]`` for pair index
        ``k = 8*byte + bit``, offsets (x right, y down) from the keypoint.

    Raises
    ------
    RuntimeError
        If the amplitude is not localised, the background descriptor is not
        all zeros, or some bit is not found exactly once as a first point and
        exactly once as a second point.
    """
    check_amplitude_localised(BASE, AMPLITUDE)
    orb = make_orb()
    keypoint = cv2.KeyPoint(
        float(CENTER[0]), float(CENTER[1]), PATCH_SIZE, 0.0, 1.0, 0, -1
    )
    background = np.full((IMAGE_SIZE, IMAGE_SIZE), BASE, dtype=np.uint8)
    if _descriptor_bits(orb, background, keypoint).any():
        raise RuntimeError("descriptor of a constant image is not all zeros")

    # found[0] collects first points (pixel lowered), found[1] second points
    # (pixel raised); each entry is the list of offsets at which the bit fired.
    found = ([[] for _ in range(N_PAIRS)], [[] for _ in range(N_PAIRS)])
    offsets = range(-SCAN_RADIUS, SCAN_RADIUS + 1)
    for dy in offsets:
        for dx in offsets:
            for which, sign in ((0, -1), (1, +1)):
                img = background.copy()
                img[CENTER[1] + dy, CENTER[0] + dx] = BASE + sign * AMPLITUDE
                for k in np.flatnonzero(_descriptor_bits(orb, img, keypoint)):
                    found[which][k].append((dx, dy))

    bad = [
        f"pair {k} {role} point found {len(found[which][k])} times"
        for k in range(N_PAIRS)
        for which, role in ((0, "first"), (1, "second"))
        if len(found[which][k]) != 1
    ]
    if bad:
        raise RuntimeError(
            "BRIEF pattern measurement failed: " + "; ".join(bad[:8])
            + (f"; ... ({len(bad)} problems)" if len(bad) > 8 else "")
        )
    return np.array(
        [found[0][k][0] + found[1][k][0] for k in range(N_PAIRS)], dtype=int
    )


def to_json(pairs):
    """Serialise measured pairs with provenance, one pair per line.

    Parameters
    ----------
    pairs : numpy.ndarray
        Shape (256, 4) integer array from :func:`measure`.

    Returns
    -------
    str
        JSON document ``{"provenance": {...}, "pairs": [[x1, y1, x2, y2], ...]}``.
    """
    provenance = {
        "method": METHOD,
        "opencv_version": cv2.__version__,
        "script": "scripts/measure_pattern.py",
        "measured": datetime.date.today().isoformat(),
    }
    prov_text = json.dumps(provenance, indent=2).replace("\n", "\n  ")
    pair_lines = ",\n".join(
        "    " + json.dumps([int(v) for v in row]) for row in pairs
    )
    return (
        "{\n"
        f'  "provenance": {prov_text},\n'
        '  "pairs": [\n'
        f"{pair_lines}\n"
        "  ]\n"
        "}\n"
    )


def main(argv=None):
    """Measure the pattern and write it, or check it against a file.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments; defaults to ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit status: 0 on success, 1 if ``--check`` finds a difference.
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        default=REPO_ROOT / DEFAULT_OUTPUT,
        help=f"pattern JSON file (default: {DEFAULT_OUTPUT} in the repository)",
    )
    parser.add_argument(
        "--check",
        action="store_true",
        help="compare the measurement with the file instead of writing it",
    )
    args = parser.parse_args(argv)
    pairs = measure()
    if args.check:
        try:
            stored = np.array(json.loads(args.output.read_text())["pairs"], dtype=int)
        except (OSError, ValueError, KeyError) as exc:
            print(f"{args.output}: cannot read stored pattern: {exc}", file=sys.stderr)
            return 1
        if stored.shape != pairs.shape or not np.array_equal(stored, pairs):
            n = len(pairs) if stored.shape != pairs.shape else int(
                (stored != pairs).any(axis=1).sum()
            )
            print(
                f"{args.output}: stored pattern differs from measurement "
                f"(OpenCV {cv2.__version__}, {n} pair(s) differ)",
                file=sys.stderr,
            )
            return 1
        print(f"{args.output}: matches measurement (OpenCV {cv2.__version__})")
        return 0
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(to_json(pairs))
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
