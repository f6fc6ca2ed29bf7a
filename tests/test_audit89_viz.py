"""Colour-bar tick labels and the range a command reports, written by one rule: distinct and readable
for a narrow range (0..0.01 gave 0.01 three times and 0.00 three times) and a huge offset
(1000000..1000001 gave 1e+06 six times)."""

from __future__ import annotations

import numpy as np
import pytest

from tcstereo_cli.viz import _colour_bar_cached, colour_bar


def _ticks(height: int, vmin: float, vmax: float) -> list[str]:
    """The tick labels colour_bar draws, read from what it is given to draw (the text of each tick)."""
    import tcstereo_cli.viz as viz

    seen: list[list[str]] = []
    real = viz._draw_bar

    def spy(h, label, colours, ticks):  # noqa: ANN001, ANN202
        seen.append([text for _, text in ticks])
        return real(h, label, colours, ticks)

    _colour_bar_cached.cache_clear()
    viz._draw_bar = spy
    try:
        colour_bar(height, vmin, vmax)
    finally:
        viz._draw_bar = real
        _colour_bar_cached.cache_clear()
    return seen[0]


@pytest.mark.parametrize(("vmin", "vmax", "labels"), [
    (0.0, 0.01, ["0.000", "0.002", "0.004", "0.006", "0.008", "0.010"]),
    (1e6, 1e6 + 1, ["1000000", "1000000.2", "1000000.4", "1000000.6", "1000000.8", "1000001"]),
    (0.0, 64.0, ["0", "13", "26", "38", "51", "64"]),
    (-1e308, 1e308, ["-1e+308", "-6e+307", "-2e+307", "2e+307", "6e+307", "1e+308"]),
])
def test_colour_bar_ticks_are_distinct_with_the_digits_their_spacing_needs(vmin, vmax, labels) -> None:
    assert _ticks(240, vmin, vmax) == labels


def test_labels_get_a_digit_more_until_rounding_tells_them_apart() -> None:
    from tcstereo_cli.viz import format_values

    # values closer than the step said: at its one decimal both are "0.2", so a second is given
    assert format_values([0.21, 0.24], 0.1) == ["0.21", "0.24"]
    assert format_values([1.0, 1.0004], 0.001) == ["1.0000", "1.0004"]
    assert format_values([-0.0001, 1.0], 1.0) == ["0", "1"]  # -0 is written 0
    assert np.unique(format_values(list(np.linspace(5e6, 5e6 + 0.5, 6)), 0.1)).size == 6


def test_the_range_of_a_summary_is_written_by_the_same_rule() -> None:
    from tcstereo_cli.viz import format_range

    assert format_range(0.0, 0.01) == "0.000..0.010"  # was "0.0..0.0"
    assert format_range(1e6, 1e6 + 1) == "1000000..1000001"  # was "1e+06..1e+06"
    assert format_range(2.625, 47.375) == "2.6..47.4" and format_range(10, 12) == "10.0..12.0"  # one decimal, as before
