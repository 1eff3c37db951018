"""Separable 7x7 Gaussian blur of sigma 2 (the model of ``hw/gaussian.py``).

Integer kernels (``gaussian="opencv"`` or an integer q):

* One 7-tap kernel ``k`` of non-negative integers summing to ``2**q`` is applied along rows,
  then along columns, in exact integer arithmetic, and the sum is rounded once:
  ``out = (v + 2**(2q-1)) >> 2q``. Intermediate widths: 8 + q bits after the row pass,
  8 + 2q bits after the column pass. No intermediate rounding.
* ``"opencv"`` is ``(18, 34, 48, 56, 48, 34, 18)`` with q = 8; it reproduces
  ``cv2.GaussianBlur(img, (7, 7), 2)`` on uint8 images exactly. Every coefficient is a sum or
  difference of at most two powers of two, so the hardware multiplies by shifts and adds.
* ``q`` (6..16): ``round(g_i * 2**q)`` of the normalised float kernel ``g_i = exp(-(i-3)^2 / 8)``,
  with the centre tap adjusted so that the sum is exactly ``2**q``.
* Borders are reflected without repeating the edge (OpenCV's BORDER_REFLECT_101). No keypoint
  ever sees a reflected pixel: with ``border >= 21`` the farthest sample of the steered pattern
  (18 pixels) plus the kernel radius (3) stays inside the image.

``"float"`` (reference only) is the float32 separable blur with ``cv2.getGaussianKernel(7, 2)``
rounded to nearest, which reproduces the blur inside ``cv2.ORB`` bit for bit.
"""

import functools

import numpy as np

__all__ = ["RADIUS", "kernel", "blur", "blur_float"]

RADIUS = 3
_OPENCV = (18, 34, 48, 56, 48, 34, 18)


@functools.cache
def kernel(gaussian):
    """Return ``(taps, q)`` of an integer kernel: 7 integers summing to ``2**q``.

    Parameters
    ----------
    gaussian : str or int
        ``"opencv"`` or an integer q (the configuration's ``gaussian`` field).
    """
    if gaussian == "opencv":
        return _OPENCV, 8
    if gaussian == "float" or not isinstance(gaussian, int):
        raise ValueError(f"gaussian must be 'opencv' or an integer q for an integer kernel, not {gaussian!r}")
    q = gaussian
    g = np.exp(-((np.arange(7) - 3) ** 2) / 8.0)
    taps = [int(v) for v in np.rint(g / g.sum() * 2 ** q)]
    taps[3] += 2 ** q - sum(taps)
    return tuple(taps), q


def _separable(img, taps, q):
    """Exact integer sum of the separable kernel over the reflect-101 padded image."""
    # The row pass fits 16 bits up to q = 8 (255 * 2**8 < 2**16); narrower words are faster.
    row_t = np.uint16 if q <= 8 else np.uint32
    col_t = np.uint32 if 8 + 2 * q <= 32 else np.uint64
    p = np.pad(img, RADIUS, mode="reflect").astype(row_t)    # numpy's "reflect" is reflect-101
    h, w = img.shape
    # Symmetric kernel: add mirrored taps first, then multiply once per distinct coefficient.
    row = p[:, 3:3 + w] * row_t(taps[3])
    for i in range(3):
        row += (p[:, i:i + w] + p[:, 6 - i:6 - i + w]) * row_t(taps[i])
    row = row.astype(col_t)
    col = row[3:3 + h] * col_t(taps[3])
    for i in range(3):
        col += (row[i:i + h] + row[6 - i:6 - i + h]) * col_t(taps[i])
    return col


def blur(image, gaussian="opencv"):
    """Blur an 8-bit image with an integer kernel and one final rounding.

    Parameters
    ----------
    image : numpy.ndarray of uint8, shape (H, W)
    gaussian : str or int
        ``"opencv"`` or an integer q.

    Returns
    -------
    numpy.ndarray of uint8, shape (H, W)
    """
    taps, q = kernel(gaussian)
    v = _separable(np.asarray(image), taps, q)
    v += v.dtype.type(1 << (2 * q - 1))
    v >>= v.dtype.type(2 * q)
    return v.astype(np.uint8)


def blur_float(image):
    """Blur as ``cv2.ORB`` does: float32 separable sigma-2 kernel, rounded to nearest (even).

    Uses ``cv2.sepFilter2D`` in float32, whose summation order is what makes it bit-exact with
    ``cv2.ORB`` (a float64 blur differs at a few pixels whose value is close to x.5).
    """
    import cv2

    k = cv2.getGaussianKernel(7, 2).astype(np.float32)
    v = cv2.sepFilter2D(np.asarray(image).astype(np.float32), cv2.CV_32F, k, k,
                        borderType=cv2.BORDER_REFLECT_101)
    return np.rint(v).astype(np.uint8)
