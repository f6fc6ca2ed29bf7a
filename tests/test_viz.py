"""Colour maps, fixed ranges, colour bar, panels and error maps."""

from __future__ import annotations

import numpy as np
import pytest

from tcstereo_cli.viz import (
    COLORMAPS,
    INVALID_RGB,
    ColourScale,
    colorize_disparity,
    colormap_lut,
    colour_bar,
    compose_panel,
    error_map,
    robust_range,
)


@pytest.mark.parametrize("cmap", COLORMAPS)
def test_every_colormap_is_a_256_entry_rgb_table(cmap):
    lut = colormap_lut(cmap)
    assert lut.shape == (256, 3) and lut.dtype == np.uint8
    assert len(np.unique(lut, axis=0)) > 100  # a real ramp, not a constant


def test_kitti_table_runs_black_blue_red_magenta_green_cyan_yellow_white():
    lut = colormap_lut("kitti").astype(int)
    np.testing.assert_array_equal(lut[0], [0, 0, 0])
    np.testing.assert_array_equal(lut[255], [255, 255, 255])
    # anchors at cumulative widths 114, 299, 413, 587, 701, 886 of 1000 (index = round(255 * t))
    anchors = {0.114: [0, 0, 255], 0.299: [255, 0, 0], 0.413: [255, 0, 255], 0.587: [0, 255, 0],
               0.701: [0, 255, 255], 0.886: [255, 255, 0]}
    for t, rgb in anchors.items():
        np.testing.assert_allclose(lut[int(round(255 * t))], rgb, atol=8)
    # inside the first segment blue grows linearly: entry 15 is t = 15/255, blue = 255 * t / 0.114
    np.testing.assert_allclose(lut[15], [0, 0, 255 * (15 / 255) / 0.114], atol=0.5)


def test_turbo_runs_from_dark_blue_to_dark_red_in_rgb_order():
    lut = colormap_lut("turbo").astype(int)
    assert lut[0, 2] > lut[0, 0]  # low end bluish (catches a BGR/RGB swap)
    assert lut[255, 0] > lut[255, 2]  # high end reddish


def test_unknown_colormap_lists_the_known_ones():
    with pytest.raises(ValueError, match="unknown colour map 'rainbow'.*turbo.*kitti"):
        colormap_lut("rainbow")


def test_colorize_invalid_is_the_invalid_grey_and_range_is_clipped():
    disp = np.array([[0.0, -3.0, np.nan, np.inf], [10.0, 5.0, 20.0, 30.0]], dtype=np.float32)
    img = colorize_disparity(disp, vmin=10.0, vmax=20.0, cmap="turbo")
    lut = colormap_lut("turbo")
    assert img.shape == (2, 4, 3) and img.dtype == np.uint8
    np.testing.assert_array_equal(img[0], [INVALID_RGB] * 4)  # 0, negative, NaN, inf -> the invalid grey
    np.testing.assert_array_equal(img[1, 0], lut[0])  # == vmin
    np.testing.assert_array_equal(img[1, 1], lut[0])  # below vmin -> clipped
    np.testing.assert_array_equal(img[1, 2], lut[255])  # == vmax
    np.testing.assert_array_equal(img[1, 3], lut[255])  # above vmax -> clipped


def test_fixed_range_gives_a_value_the_same_colour_in_every_frame():
    a = np.array([[12.5, 30.0]], dtype=np.float32)
    b = np.array([[12.5, 1.0]], dtype=np.float32)  # other content, same value at [0, 0]
    ca = colorize_disparity(a, 10.0, 20.0, "viridis")
    cb = colorize_disparity(b, 10.0, 20.0, "viridis")
    np.testing.assert_array_equal(ca[0, 0], cb[0, 0])
    np.testing.assert_array_equal(ca[0, 0], colormap_lut("viridis")[64])  # 0.25 * 255 = 63.75 -> 64


def test_colorize_rejects_non_2d():
    with pytest.raises(ValueError, match=r"\[2, 2, 1\]"):
        colorize_disparity(np.zeros((2, 2, 1)), 0, 1)


def test_robust_range_is_the_percentiles_of_valid_pixels_over_all_frames():
    frames = [np.arange(1, 51, dtype=np.float32).reshape(5, 10), np.arange(51, 101, dtype=np.float32).reshape(5, 10)]
    frames.append(np.zeros((5, 10), np.float32))  # invalid only: ignored
    lo, hi = robust_range(iter(frames), lo=1, hi=99)
    # np.percentile(1..100, 1) = 1 + 0.01 * 99 = 1.99 and symmetric at the top
    assert lo == pytest.approx(1.99) and hi == pytest.approx(99.01)


def test_robust_range_memory_bound_sample_stays_close_and_deterministic():
    rng = np.random.default_rng(3)
    frames = [rng.uniform(10, 110, (20, 30)).astype(np.float32) for _ in range(40)]
    a = robust_range(frames, lo=5, hi=95, per_frame=100, capacity=500)
    b = robust_range(frames, lo=5, hi=95, per_frame=100, capacity=500)
    assert a == b
    # uniform on [10, 110]: 5th / 95th percentiles 15 and 105, estimated from 500 samples
    assert a[0] == pytest.approx(15, abs=3) and a[1] == pytest.approx(105, abs=3)


def test_robust_range_of_nothing_valid_and_of_a_constant():
    assert robust_range([np.zeros((3, 3))]) == (0.0, 1.0)
    lo, hi = robust_range([np.full((3, 3), 20.0)])
    assert (lo, hi) == (19.5, 20.5)


def test_colour_bar_has_vmax_on_top_and_vmin_at_the_bottom():
    bar = colour_bar(120, 0.0, 64.0, "turbo", "disp [px]")
    lut = colormap_lut("turbo")
    assert bar.shape[0] == 120 and bar.dtype == np.uint8
    x = int(np.argmax(bar.any(axis=2).sum(axis=0)))  # the colour strip is the most filled column
    col = bar[:, x]
    assert bar.any(axis=2)[:, x].sum() > 60
    coloured = np.where((col.max(axis=1) != col.min(axis=1)))[0]  # turbo colours are not grey; the white text is
    np.testing.assert_array_equal(col[coloured[0]], lut[255])
    np.testing.assert_array_equal(col[coloured[-1]], lut[0])
    with pytest.raises(ValueError, match="vmax > vmin"):
        colour_bar(120, 5.0, 5.0)


def test_compose_panel_layouts():
    left = np.full((20, 30, 3), 100, np.uint8)
    disp = np.full((20, 30, 3), 200, np.uint8)
    err = np.full((20, 30, 3), 50, np.uint8)
    side = compose_panel(left, disp, "side")
    assert side.shape == (20, 60, 3)
    np.testing.assert_array_equal(side[:, :30], left)
    np.testing.assert_array_equal(side[:, 30:], disp)
    stack = compose_panel(left, disp, "stack", extra=[err])
    assert stack.shape == (60, 30, 3)
    np.testing.assert_array_equal(stack[40:], err)
    only = compose_panel(None, disp, "disp", bar=ColourScale(0, 10, "kitti"))
    bar = colour_bar(20, 0, 10, "kitti", "disp [px]")
    assert only.shape == (20, 30 + bar.shape[1], 3)
    np.testing.assert_array_equal(only[:, 30:], bar)
    with pytest.raises(ValueError, match="needs the left image"):
        compose_panel(None, disp, "side")
    with pytest.raises(ValueError, match=r"\[20, 31, 3\]"):
        compose_panel(np.zeros((20, 31, 3), np.uint8), disp, "side")


def test_error_map_bins():
    gt = np.array([[10.0, 10.0, 10.0, 10.0, 0.0, 10.0]], dtype=np.float32)
    pred = np.array([[10.0, 12.0, 110.0, 0.0, 5.0, 10.1]], dtype=np.float32)
    img = error_map(pred, gt)
    from tcstereo_cli.viz import _ERROR_COLOURS as C

    np.testing.assert_array_equal(img[0, 0], C[0])  # error 0
    np.testing.assert_array_equal(img[0, 1], C[4])  # error 2: in (1.5, 3]
    np.testing.assert_array_equal(img[0, 2], C[9])  # error 100: beyond 48
    np.testing.assert_array_equal(img[0, 3], C[6])  # missing prediction: error = gt = 10, in (6, 12]
    np.testing.assert_array_equal(img[0, 4], INVALID_RGB)  # no ground truth: the invalid grey
    np.testing.assert_array_equal(img[0, 5], C[0])  # error 0.1 <= 0.1875
    with pytest.raises(ValueError, match="same"):
        error_map(np.zeros((2, 2)), np.zeros((2, 3)))


@pytest.mark.parametrize("cmap", COLORMAPS)
def test_invalid_pixels_differ_from_every_colour_of_the_map(cmap):
    """Black was the invalid colour and the lowest of kitti, inferno and magma: holes looked like the
    nearest 1 % of the valid pixels."""
    img = colorize_disparity(np.array([[0.0, 10.0]], np.float32), 10.0, 20.0, cmap).astype(int)
    assert np.abs(img[0, 0] - img[0, 1]).sum() >= 60  # the lowest colour of the map
    lut = colormap_lut(cmap).astype(int)
    assert np.abs(lut - img[0, 0]).sum(axis=1).min() >= 60  # and any other


def test_a_range_past_the_largest_float_colours_and_labels_its_bar():
    """-1e308..1e308: the span overflowed to inf, and the bar's ticks crashed (NaN to int)."""
    img = colorize_disparity(np.array([[5.0, 0.0]], np.float32), -1e308, 1e308, "turbo")
    np.testing.assert_array_equal(img[0, 0], colormap_lut("turbo")[128])  # the middle of the range
    bar = colour_bar(120, -1e308, 1e308)
    assert bar.shape[0] == 120 and bar.shape[1] < 100  # tick labels in %g form, not 309 digits
    with pytest.raises(ValueError, match="finite"):
        colour_bar(120, 0.0, np.inf)


def test_format_value_is_fixed_point_below_a_million_else_g():
    from tcstereo_cli.viz import format_value

    assert format_value(24.687, 1) == "24.7"
    assert format_value(-3.0, 0) == "-3"
    assert format_value(999_999.94, 1) == "999999.9"
    assert format_value(1e308, 1) == "1e+308" and format_value(-2.5e6, 0) == "-2.5e+06"


def test_error_bar_is_the_legend_of_the_error_map():
    """The error panel had no legend: its bar shows every error colour, the largest on top."""
    from tcstereo_cli.viz import _ERROR_COLOURS as C
    from tcstereo_cli.viz import error_bar

    bar = error_bar(240)
    assert bar.shape[0] == 240 and bar.dtype == np.uint8
    x = int(np.argmax(bar.any(axis=2).sum(axis=0)))  # the colour strip is the most filled column
    col = bar[:, x].astype(int)
    rows = [tuple(c) for c in col if c.any() and not (c == c[0]).all()]  # coloured rows, top first
    assert list(dict.fromkeys(rows)) == [tuple(c) for c in C[::-1].astype(int)]
    disp = np.full((30, 40, 3), 200, np.uint8)
    panel = compose_panel(None, disp, "disp", bar=ColourScale(0, 10), extra=[disp], error_legend=True)
    assert panel.shape[1] == 80 + colour_bar(30, 0, 10).shape[1] + error_bar(30).shape[1]
    np.testing.assert_array_equal(panel[:, -error_bar(30).shape[1]:], error_bar(30))
