"""Tests of the measured BRIEF pattern (``orbacc.model.pattern``).

The pattern is re-measured through ``cv2.ORB.compute`` with
``scripts/measure_pattern.py`` and compared with the committed data, then
checked to reproduce ``cv2.ORB`` descriptors on a real photograph.

ORB samples a blurred image.  Of the candidate blurs in
``measure_pattern.candidate_blurs`` only the float32 separable 7x7 sigma-2
Gaussian rounded to nearest (ties to even) reproduces ``cv2.ORB``
(OpenCV 5.1) bit for bit at angle 0, both on ORB's own 500 keypoints of
``skimage.data.camera()`` and on every keypoint position of it.
``cv2.GaussianBlur`` on uint8 differs from it at 5635 pixels (202 wrong bits
on the 500 keypoints, 92225 on the dense grid); the float64 blur differs at
2 near-tie pixels (0 wrong bits on the 500 keypoints, 115 on the dense grid).
"""

import importlib.util
from pathlib import Path

import cv2
import numpy as np
import pytest
import skimage.data

from orbacc.model.pattern import load_pattern, load_provenance

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "measure_pattern.py"
BORDER = 31  # ORB's edgeThreshold: keypoints closer to the border are dropped
ORB_BLUR = "separable_float32"


@pytest.fixture(scope="module")
def measure_pattern():
    """Import ``scripts/measure_pattern.py`` as a module."""
    spec = importlib.util.spec_from_file_location("measure_pattern", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def camera():
    """Grey 512x512 uint8 photograph."""
    return skimage.data.camera()


def _brief_descriptors(blurred, centres, pattern):
    """Compute BRIEF descriptors at angle 0 in numpy.

    Parameters
    ----------
    blurred : numpy.ndarray
        2-D uint8 image as sampled by ORB (already blurred).
    centres : numpy.ndarray
        Shape (n, 2) integer keypoint centres ``(x, y)``.
    pattern : numpy.ndarray
        Shape (256, 4) pairs ``[x1, y1, x2, y2]``.

    Returns
    -------
    numpy.ndarray
        Shape (n, 32) uint8 descriptors, bit ``k % 8`` of byte ``k // 8``
        set when ``I(p1) < I(p2)`` for pair ``k``.
    """
    x = centres[:, 0, None]
    y = centres[:, 1, None]
    first = blurred[y + pattern[:, 1], x + pattern[:, 0]]
    second = blurred[y + pattern[:, 3], x + pattern[:, 2]]
    return np.packbits(first < second, axis=1, bitorder="little")


def _orb_descriptors_at_angle_0(orb, image, keypoints):
    """Describe copies of ``keypoints`` turned to angle 0 with ``cv2.ORB``.

    Parameters
    ----------
    orb : cv2.ORB
        ORB instance.
    image : numpy.ndarray
        uint8 image.
    keypoints : sequence of cv2.KeyPoint
        Keypoints at octave 0 with integer coordinates.

    Returns
    -------
    centres : numpy.ndarray
        Shape (n, 2) integer centres of the keypoints ORB kept.
    descriptors : numpy.ndarray
        Shape (n, 32) uint8 descriptors from ``cv2.ORB.compute``.
    """
    upright = [
        cv2.KeyPoint(
            kp.pt[0], kp.pt[1], kp.size, 0.0, kp.response, kp.octave, kp.class_id
        )
        for kp in keypoints
    ]
    kept, descriptors = orb.compute(image, upright)
    assert all(kp.angle == 0.0 and kp.octave == 0 for kp in kept)
    centres = np.array([kp.pt for kp in kept])
    assert np.array_equal(centres, np.rint(centres)), "non-integer keypoint centres"
    return centres.astype(np.intp), descriptors


def test_load_pattern_is_cached_read_only_int16():
    pattern = load_pattern()
    assert pattern.shape == (256, 4)
    assert pattern.dtype == np.int16
    assert not pattern.flags.writeable
    assert load_pattern() is pattern


def test_provenance_names_script_and_opencv():
    provenance = load_provenance()
    assert provenance["script"] == "scripts/measure_pattern.py"
    assert set(provenance) == {"method", "opencv_version", "script", "measured"}


def test_remeasured_pattern_equals_committed(measure_pattern):
    measured = measure_pattern.measure()
    assert measured.shape == (256, 4)
    np.testing.assert_array_equal(measured, load_pattern())


def test_pattern_geometry():
    pattern = load_pattern().astype(int)
    assert np.abs(pattern).max() <= 13
    assert not np.any(np.all(pattern[:, :2] == pattern[:, 2:], axis=1))


def test_reproduces_orb_descriptors_on_orb_keypoints(measure_pattern, camera):
    orb = measure_pattern.make_orb()
    keypoints = orb.detect(camera, None)
    assert len(keypoints) >= 300
    centres, expected = _orb_descriptors_at_angle_0(orb, camera, keypoints)
    assert len(centres) == len(keypoints)
    blurred = measure_pattern.candidate_blurs(camera)[ORB_BLUR]
    got = _brief_descriptors(blurred, centres, load_pattern())
    np.testing.assert_array_equal(got, expected)


def test_reproduces_orb_descriptors_at_every_position(measure_pattern, camera):
    height, width = camera.shape
    ys, xs = np.mgrid[BORDER : height - BORDER, BORDER : width - BORDER]
    keypoints = [
        cv2.KeyPoint(float(x), float(y), 31.0, 0.0, 1.0, 0, -1)
        for x, y in zip(xs.ravel(), ys.ravel())
    ]
    orb = measure_pattern.make_orb()
    centres, expected = _orb_descriptors_at_angle_0(orb, camera, keypoints)
    assert len(centres) == len(keypoints)
    blurred = measure_pattern.candidate_blurs(camera)[ORB_BLUR]
    pattern = load_pattern()
    for chunk in np.array_split(np.arange(len(centres)), 20):
        got = _brief_descriptors(blurred, centres[chunk], pattern)
        np.testing.assert_array_equal(got, expected[chunk])
