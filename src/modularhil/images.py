"""PNG files of 8-bit images (plates, annotated attempts, question pictures), by Pillow.

An image is a ``uint8`` array of shape (H, W) (grey), (H, W, 3) (RGB) or (H, W, 4)
(RGBA). :func:`encode_png` and :func:`write_png` take exactly those and raise
:class:`ValueError` on anything else; :func:`decode_png` gives them back pixel for
pixel. Needs Pillow, which the extras that show or send pictures install
(``feeding``, ``web``, ``voice``, ``clip``).
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import numpy.typing as npt

try:
    from PIL import Image
except ImportError:
    raise ImportError(
        "modularhil.images needs Pillow: pip install 'modularhil[feeding]' "
        "(the web, voice and clip extras include it too)",
        name="PIL",
    ) from None

U8 = npt.NDArray[np.uint8]

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# what each PNG kind Pillow opens becomes: 1-bit grey -> grey, grey + alpha -> RGBA
_AS = {"1": "L", "L": "L", "LA": "RGBA", "RGB": "RGB", "RGBA": "RGBA"}


def _checked(image: npt.ArrayLike) -> U8:
    a = np.asarray(image)
    if a.dtype != np.uint8:
        raise ValueError(
            f"expected a uint8 image, got dtype {a.dtype} "
            "(convert with np.clip(a, 0, 255).astype(np.uint8))"
        )
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (3, 4))):
        raise ValueError(f"expected an (H, W), (H, W, 3) or (H, W, 4) image, got shape {a.shape}")
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"expected an image of at least 1 x 1 pixels, got shape {a.shape}")
    return np.ascontiguousarray(a)


def encode_png(image: npt.ArrayLike, compress_level: int = 1) -> bytes:
    """The PNG bytes of a uint8 (H, W), (H, W, 3) or (H, W, 4) image.

    ``compress_level`` is zlib's, 0-9. The default 1 is fast: a 640 x 480 camera
    frame takes about 24 ms and 435 kB, against 87-100 ms and 426 kB at Pillow's
    default 6, and every logged frame is encoded once. The pixels are the same at
    every level."""
    if not 0 <= compress_level <= 9:
        raise ValueError(f"compress_level must be in 0..9, got {compress_level!r}")
    buffer = io.BytesIO()
    Image.fromarray(_checked(image)).save(buffer, format="PNG", compress_level=compress_level)
    return buffer.getvalue()


def write_png(path: str | Path, image: npt.ArrayLike) -> Path:
    """Write the image as a PNG file, atomically (a reader never sees half a file);
    the folder is made if missing. Returns the path."""
    data = encode_png(image)  # a bad image raises before anything is touched
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    try:
        tmp.write_bytes(data)
        tmp.replace(p)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return p


def decode_png(data: bytes) -> U8:
    """PNG bytes -> a uint8 (H, W) grey, (H, W, 3) RGB or (H, W, 4) RGBA image.

    Palette PNGs come back as RGB (RGBA if they have transparency), grey + alpha as
    RGBA, 1-bit grey as grey 0/255. 16-bit PNGs are refused rather than rounded.
    Raises :class:`ValueError` if ``data`` is not a PNG Pillow can read."""
    if bytes(data[:8]) != _SIGNATURE:
        raise ValueError("not a PNG")
    if bytes(data[12:16]) == b"IHDR" and len(data) > 24 and data[24] == 16:
        raise ValueError("16-bit PNGs are not supported (8 bits per sample expected)")
    try:
        with Image.open(io.BytesIO(data), formats=["PNG"]) as im:
            im.load()
            if im.mode == "P":
                target = "RGBA" if "transparency" in im.info else "RGB"
            else:
                target = _AS.get(im.mode, "")
            if not target:
                raise ValueError(f"unsupported PNG pixel mode {im.mode!r}")
            out = np.asarray(im if im.mode == target else im.convert(target), dtype=np.uint8)
    except ValueError:
        raise
    except Exception as e:  # Pillow's OSError, SyntaxError, zlib.error, bombs...
        raise ValueError(f"not a readable PNG: {type(e).__name__}: {e}") from None
    return np.ascontiguousarray(out)


__all__ = ["U8", "decode_png", "encode_png", "write_png"]


def read_image(path: str | Path) -> U8:
    """Any picture Pillow reads (PNG, JPEG, ...) as RGB uint8 HxWx3."""
    from PIL import UnidentifiedImageError

    try:
        with Image.open(path) as im:
            rgb: U8 = np.asarray(im.convert("RGB"), dtype=np.uint8).copy()
    except (UnidentifiedImageError, OSError) as e:
        raise ValueError(f"{path}: not a picture ({e})") from None
    return rgb
