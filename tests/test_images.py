"""modularhil.images: PNGs by Pillow, pixel-exact both ways, strict about its input."""

from __future__ import annotations

import io
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from modularhil.images import decode_png, encode_png, write_png

SHAPES = [(1, 1), (7, 5), (48, 64), (1, 1, 3), (9, 13, 3), (48, 64, 3), (1, 1, 4), (9, 13, 4)]


def _random(shape: tuple[int, ...], seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _png_with_filters(image: np.ndarray) -> bytes:
    """A PNG (grey, RGB or RGBA) made by hand whose rows cycle through all five
    filter types (0 none, 1 sub, 2 up, 3 average, 4 Paeth)."""
    h, w = image.shape[:2]
    bpp = 1 if image.ndim == 2 else image.shape[2]
    a = image.astype(np.int64).reshape(h, w * bpp)
    out = bytearray()
    for y in range(h):
        kind = y % 5
        prev = a[y - 1] if y else np.zeros(w * bpp, np.int64)
        left = np.concatenate([np.zeros(bpp, np.int64), a[y, :-bpp]])
        up_left = np.concatenate([np.zeros(bpp, np.int64), prev[:-bpp]])
        if kind == 0:
            pred = np.zeros_like(prev)
        elif kind == 1:
            pred = left
        elif kind == 2:
            pred = prev
        elif kind == 3:
            pred = (left + prev) // 2
        else:
            p = left + prev - up_left
            pa, pb, pc = abs(p - left), abs(p - prev), abs(p - up_left)
            pred = np.where((pa <= pb) & (pa <= pc), left, np.where(pb <= pc, prev, up_left))
        out += bytes([kind]) + ((a[y] - pred) & 0xFF).astype(np.uint8).tobytes()
    colour = {1: 0, 3: 2, 4: 6}[bpp]
    header = struct.pack(">IIBBBBB", w, h, 8, colour, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + _chunk(b"IHDR", header)
        + _chunk(b"IDAT", zlib.compress(bytes(out)))
        + _chunk(b"IEND", b"")
    )


def _row_filters(png: bytes) -> set[int]:
    """The filter types used by the rows of a non-interlaced 8-bit PNG."""
    pos, idat, header = 8, b"", b""
    while pos < len(png):
        (length,) = struct.unpack(">I", png[pos : pos + 4])
        kind, body = png[pos + 4 : pos + 8], png[pos + 8 : pos + 8 + length]
        header = body if kind == b"IHDR" else header
        idat += body if kind == b"IDAT" else b""
        pos += 12 + length
    w, h, _, colour = struct.unpack(">IIBB", header[:10])
    stride = w * {0: 1, 2: 3, 6: 4}[colour] + 1
    rows = zlib.decompress(idat)
    return {rows[y * stride] for y in range(h)}


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: "x".join(map(str, s)))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_encode_then_decode_gives_the_same_pixels(shape, seed):
    image = _random(shape, seed)
    png = encode_png(image)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    back = decode_png(png)
    assert back.dtype == np.uint8 and back.shape == image.shape
    np.testing.assert_array_equal(back, image)
    assert encode_png(image) == png  # the same image always gives the same bytes


@pytest.mark.parametrize("shape", [(9, 13), (9, 13, 3), (9, 13, 4)])
def test_write_then_read_gives_the_same_pixels(tmp_path, shape):
    image = _random(shape, 3)
    path = write_png(tmp_path / "new" / "folder" / "image.png", image)
    assert path == tmp_path / "new" / "folder" / "image.png"
    assert sorted(p.name for p in path.parent.iterdir()) == ["image.png"]  # no .tmp left
    np.testing.assert_array_equal(decode_png(path.read_bytes()), image)
    with Image.open(path) as im:  # an ordinary PNG to any other reader too
        np.testing.assert_array_equal(np.asarray(im), image)
    other = _random(shape, 4)
    write_png(str(path), other)  # overwrites, str paths too
    np.testing.assert_array_equal(decode_png(path.read_bytes()), other)


def test_views_and_array_likes_are_encoded_as_their_pixels():
    image = _random((20, 30, 3), 5)
    for view in (image[::2, ::3], image[:, ::-1], image.transpose(1, 0, 2), image[..., 0]):
        np.testing.assert_array_equal(decode_png(encode_png(view)), view)
    as_list = image[:2, :2].tolist()
    with pytest.raises(ValueError, match="uint8"):  # a list is int64: say so, do not guess
        encode_png(as_list)


@pytest.mark.parametrize("shape", [(11, 13), (11, 13, 3), (11, 13, 4)])
def test_every_row_filter_is_undone(shape):
    image = _random(shape, 7)
    png = _png_with_filters(image)
    assert _row_filters(png) == {0, 1, 2, 3, 4}
    np.testing.assert_array_equal(decode_png(png), image)


def test_pillow_optimised_and_our_own_pngs_use_filters_and_still_round_trip():
    """A smooth picture makes the encoder pick filters other than 0 (none)."""
    y, x = np.mgrid[0:40, 0:50]
    image = np.dstack([x * 5, y * 6, (x + y) * 2]).astype(np.uint8)
    ours = encode_png(image)
    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, "PNG", optimize=True)
    for png in (ours, buffer.getvalue()):
        assert _row_filters(png) - {0}
        np.testing.assert_array_equal(decode_png(png), image)


def test_other_png_kinds_are_widened_without_loss():
    rgb = _random((6, 8, 3), 8)
    palette = Image.fromarray(rgb).quantize(colors=16)
    buffer = io.BytesIO()
    palette.save(buffer, "PNG")
    np.testing.assert_array_equal(decode_png(buffer.getvalue()), np.asarray(palette.convert("RGB")))

    grey = _random((6, 8), 9)
    alpha = _random((6, 8), 10)
    buffer = io.BytesIO()
    Image.fromarray(np.dstack([grey, alpha])).save(buffer, "PNG")  # grey + alpha (LA)
    la = decode_png(buffer.getvalue())
    assert la.shape == (6, 8, 4)
    np.testing.assert_array_equal(la, np.dstack([grey, grey, grey, alpha]))

    bits = _random((6, 8), 11) > 127
    buffer = io.BytesIO()
    Image.fromarray(bits).save(buffer, "PNG")  # 1-bit
    np.testing.assert_array_equal(decode_png(buffer.getvalue()), bits.astype(np.uint8) * 255)


def test_unreadable_or_16_bit_pngs_are_value_errors():
    buffer = io.BytesIO()
    Image.fromarray(np.arange(12, dtype=np.uint16).reshape(3, 4) * 5000).save(buffer, "PNG")
    with pytest.raises(ValueError, match="16-bit"):
        decode_png(buffer.getvalue())
    good = encode_png(_random((8, 8, 3)))
    for data, match in [
        (b"GIF89a" + bytes(40), "not a PNG"),
        (b"", "not a PNG"),
        (good[:8], "not a readable PNG"),
        (good[:50], "not a readable PNG"),
        (good[:33] + b"IDAT" + bytes(20), "not a readable PNG"),
    ]:
        with pytest.raises(ValueError, match=match):
            decode_png(data)


@pytest.mark.parametrize(
    "bad,match",
    [
        (np.zeros((4, 4, 3)), "uint8.*float64"),
        (np.zeros((4, 4, 3), dtype=np.int64), "uint8.*int64"),
        (np.zeros((4, 4), dtype=bool), "uint8.*bool"),
        (np.zeros((4, 4, 3), dtype=np.uint16), "uint8.*uint16"),
        (np.zeros((4, 4, 1), dtype=np.uint8), r"shape \(4, 4, 1\)"),
        (np.zeros((4, 4, 2), dtype=np.uint8), r"shape \(4, 4, 2\)"),
        (np.zeros(16, dtype=np.uint8), r"shape \(16,\)"),
        (np.zeros((2, 4, 4, 3), dtype=np.uint8), r"shape \(2, 4, 4, 3\)"),
        (np.zeros((0, 4, 3), dtype=np.uint8), "at least 1 x 1"),
        (np.zeros((4, 0), dtype=np.uint8), "at least 1 x 1"),
    ],
)
def test_bad_images_are_refused_with_a_clear_message(tmp_path, bad, match):
    with pytest.raises(ValueError, match=match):
        encode_png(bad)
    with pytest.raises(ValueError, match=match):
        write_png(tmp_path / "sub" / "x.png", bad)
    assert not (tmp_path / "sub").exists()  # nothing written, not even the folder


def test_without_pillow_the_import_names_the_extra_to_install():
    script = (
        "import sys\n"
        "class NoPil:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'PIL' or name.startswith('PIL.'):\n"
        "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
        "sys.meta_path.insert(0, NoPil())\n"
        "try:\n"
        "    import modularhil.images\n"
        "except ImportError as e:\n"
        "    print(type(e).__name__, e.name, str(e), sep='|')\n"
    )
    src = str(Path(__file__).resolve().parents[1] / "src")
    r = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        timeout=60,
        env={"PYTHONPATH": src},
        check=True,
    )
    kind, name, message = r.stdout.strip().split("|")
    assert (kind, name) == ("ImportError", "PIL")
    assert message.startswith("modularhil.images needs Pillow: pip install 'modularhil[feeding]'")


@pytest.mark.parametrize("level", [0, 1, 6, 9])
def test_every_compression_level_gives_the_same_pixels(level: int) -> None:
    a = _random((48, 64, 3), seed=level)
    smooth = np.repeat(np.arange(64, dtype=np.uint8)[None, :, None], 48 * 3).reshape(48, 64, 3)
    for image in (a, smooth):
        np.testing.assert_array_equal(decode_png(encode_png(image, compress_level=level)), image)
    # the level is honoured: a smooth image shrinks with compression, level 0 stores it raw
    assert len(encode_png(smooth, 0)) > len(encode_png(smooth, 1)) >= len(encode_png(smooth, 9))


@pytest.mark.parametrize("level", [-1, 10])
def test_a_compression_level_outside_zlibs_is_refused(level: int) -> None:
    with pytest.raises(ValueError, match=r"compress_level must be in 0\.\.9"):
        encode_png(_random((4, 4)), compress_level=level)
