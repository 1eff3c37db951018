"""Loading of input frames for the CLI and the simulators: files and bundled photographs.

``load_image(spec)`` returns a 2-D ``uint8`` array and a note. ``spec`` is either a path to an
image file or ``skimage:NAME`` for one of the photographs bundled with scikit-image
(:data:`SKIMAGE_NAMES`; nothing is ever downloaded).

Files are decoded by OpenCV (``cv2.imdecode`` with ``IMREAD_UNCHANGED``, so the stored bit depth
and channels are seen as they are) and, for formats OpenCV cannot decode, by Pillow. Colour
images are converted to grey with ``cv2.cvtColor`` (BGR channel order for OpenCV, RGB for Pillow
and scikit-image) and the note says so; an alpha channel is dropped. Images of more than 8 bits
per sample are rejected rather than scaled, since any scaling would change the FAST scores.
"""

from pathlib import Path

import cv2
import numpy as np

__all__ = ["ImageError", "load_image", "SKIMAGE_NAMES", "SKIMAGE_PREFIX"]

SKIMAGE_PREFIX = "skimage:"

# 8-bit photographs shipped inside the scikit-image package, with the file each one reads, so
# that a missing file is reported instead of being fetched from the network.
_SKIMAGE_FILES = {
    "astronaut": "astronaut.png",
    "brick": "brick.png",
    "camera": "camera.png",
    "cell": "cell.png",
    "checkerboard": "chessboard_GRAY.png",
    "chelsea": "chelsea.png",
    "clock": "clock_motion.png",
    "coffee": "coffee.png",
    "coins": "coins.png",
    "colorwheel": "color.png",
    "grass": "grass.png",
    "gravel": "gravel.png",
    "hubble_deep_field": "hubble_deep_field.jpg",
    "immunohistochemistry": "ihc.png",
    "logo": "logo.png",
    "microaneurysms": "microaneurysms.png",
    "moon": "moon.png",
    "page": "page.png",
    "retina": "retina.jpg",
    "rocket": "rocket.jpg",
    "text": "text.png",
}

#: Names accepted after ``skimage:``.
SKIMAGE_NAMES = tuple(sorted(_SKIMAGE_FILES))


class ImageError(ValueError):
    """An input image is missing, unreadable, not 8-bit or not a known photograph.

    The message is one line, fit to be shown to a user as it is.
    """


def load_image(spec):
    """Load an 8-bit grey frame from a file or a bundled scikit-image photograph.

    Parameters
    ----------
    spec : str or os.PathLike
        A path to an image file (PNG, JPEG, TIFF, PGM, BMP, ... ), or ``"skimage:NAME"`` with
        ``NAME`` in :data:`SKIMAGE_NAMES`.

    Returns
    -------
    (numpy.ndarray, str or None)
        The C-contiguous ``uint8`` array of shape (height, width) and a note on any conversion
        made (for example ``"converted 3-channel colour to grey"``), or None.

    Raises
    ------
    ImageError
        If the file is missing or unreadable, is not an image, has more than 8 bits per sample or
        an unusable shape, or the photograph name is unknown.
    """
    text = str(spec)
    if text.startswith(SKIMAGE_PREFIX):
        img, order = _load_skimage(text[len(SKIMAGE_PREFIX):]), "RGB"
    else:
        img, order = _load_file(Path(spec))
    return _to_grey(img, order, text)


def _load_skimage(name):
    import skimage.data

    if name not in _SKIMAGE_FILES:
        raise ImageError(f"unknown scikit-image photograph {name!r}; "
                         f"choose from {', '.join(SKIMAGE_NAMES)}")
    if not (Path(skimage.data.data_dir) / _SKIMAGE_FILES[name]).is_file():
        raise ImageError(f"scikit-image photograph {name!r} is not bundled with this "
                         f"scikit-image installation (it is never downloaded)")
    return getattr(skimage.data, name)()


def _load_file(path):
    """Decode a file; return the array and its channel order ("BGR" or "RGB")."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ImageError(f"image file {str(path)!r} does not exist") from None
    except OSError as e:
        raise ImageError(f"cannot read image file {str(path)!r}: {e.strerror or e}") from None
    if not data:
        raise ImageError(f"image file {str(path)!r} is empty")
    # imdecode, unlike imread, reads any path Python can and prints nothing on failure.
    try:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error:
        img = None
    if img is not None:
        return img, "BGR"
    return _load_pil(path), "RGB"


def _load_pil(path):
    from PIL import Image

    try:
        with Image.open(path) as im:
            im.load()
            mode = im.mode
            if mode == "1":
                im = im.convert("L")
            elif mode not in ("L", "RGB", "RGBA") and not (mode.startswith("I") or mode == "F"):
                im = im.convert("RGBA" if "A" in mode or "transparency" in im.info else "RGB")
            img = np.asarray(im)
    except (OSError, ValueError):    # UnidentifiedImageError is an OSError
        raise ImageError(f"image file {str(path)!r} is not an image OpenCV or Pillow can decode") from None
    if mode.startswith("I") or mode == "F":
        raise ImageError(f"image {str(path)!r} must be 8-bit, not Pillow mode {mode!r}; "
                         f"convert it to 8-bit grey first")
    return img


def _to_grey(img, order, source):
    """Check the depth and reduce the channels; return (grey uint8 array, note)."""
    img = np.asarray(img)
    if img.dtype == np.bool_:
        img = img.astype(np.uint8) * 255
    if img.dtype != np.uint8:
        bits = img.dtype.itemsize * 8
        raise ImageError(f"image {source!r} must be 8-bit, not {bits}-bit {img.dtype}; "
                         f"convert it to 8-bit grey first")
    note = None
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim == 3 and img.shape[2] == 2:
        img, note = img[:, :, 0], "dropped the alpha channel of a grey image"
    elif img.ndim == 3 and img.shape[2] in (3, 4):
        channels = img.shape[2]
        code = {("BGR", 3): cv2.COLOR_BGR2GRAY, ("BGR", 4): cv2.COLOR_BGRA2GRAY,
                ("RGB", 3): cv2.COLOR_RGB2GRAY, ("RGB", 4): cv2.COLOR_RGBA2GRAY}[order, channels]
        equal = bool((img[:, :, 0] == img[:, :, 1]).all() and (img[:, :, 1] == img[:, :, 2]).all())
        img = cv2.cvtColor(np.ascontiguousarray(img), code)
        note = (f"converted {channels}-channel {'image with equal colour channels' if equal else 'colour'}"
                f" to grey" + (" (alpha dropped)" if channels == 4 else ""))
    if img.ndim != 2:
        raise ImageError(f"image {source!r} has shape {img.shape}; expected a grey or colour picture")
    return np.ascontiguousarray(img), note
