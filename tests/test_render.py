"""The contact sheet renders: right size, not blank, and the swept boxes show."""

import numpy as np
import pytest
from PIL import Image

import procgrip
from procgrip._src import render


@pytest.fixture(scope="module")
def grippers():
    return [procgrip.generate("parallel_2f", 0), procgrip.generate("revolute_3f", 0)]


def _pixels(path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB"), dtype=np.float64)


def test_sheet_size_content_and_boxes(grippers, tmp_path):
    size = 64
    with_boxes = render.render_sheet(grippers, tmp_path / "sheet.png", size=size, draw_boxes=True)
    without = render.render_sheet(grippers, tmp_path / "plain.png", size=size, draw_boxes=False)
    assert with_boxes.path.is_file() and without.path.is_file()
    a, b = _pixels(with_boxes.path), _pixels(without.path)
    width, height = render.sheet_shape(len(grippers), size)
    assert a.shape == b.shape == (height, width, 3)
    assert width > 3 * size and height > 2 * size
    assert a.var() > 100.0  # not a flat image
    label_w, header_h, pad = render._layout(size)
    for row in range(len(grippers)):  # every tile shows something besides the background
        for col in range(3):
            y, x = header_h + row * (size + pad), label_w + col * (size + pad) + pad
            assert a[y : y + size, x : x + size].std() > 5.0, (row, col)
    changed = np.any(np.abs(a - b) > 10, axis=-1)
    tiles = changed[:, label_w:]
    open_col = tiles[:, pad : pad + size].mean()
    closed_col = tiles[:, 2 * (size + pad) + pad : 3 * (size + pad)].mean()
    assert open_col > 0.01  # the open box is drawn into the open tiles
    assert closed_col == 0.0  # and nothing into the closed ones


def test_matplotlib_fallback(grippers, tmp_path):
    result = render.render_sheet(grippers[:1], tmp_path / "mpl.png", size=48, backend="matplotlib")
    pixels = _pixels(result.path)
    assert pixels.shape[:2] == render.sheet_shape(1, 48)[::-1]
    assert pixels.var() > 100.0
