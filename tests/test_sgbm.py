"""SGBM method and the method registry."""

from __future__ import annotations

import numpy as np
import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.io.frames import open_frames
from tcstereo_cli.methods import registry
from tcstereo_cli.methods.registry import MethodOutput, create_method, default_method, register_method
from tcstereo_cli.methods.sgbm import SGBMMethod, fill_invalid_rows, num_disparities_for


def _pair(seq, i=0):
    left = dict(open_frames(seq.left).iter_frames())[i]
    right = dict(open_frames(seq.right).iter_frames())[i]
    return left, right


# ---------------------------------------------------------------- SGBM


@pytest.mark.parametrize(
    "max_disp, width, expected",
    [(1, 640, 16), (16, 640, 16), (17, 640, 32), (128, 640, 128), (130, 640, 144), (128, 64, 48), (40, 20, 16)],
)
def test_num_disparities_is_a_multiple_of_16_below_the_width(max_disp, width, expected):
    assert num_disparities_for(max_disp, width) == expected


def test_sgbm_recovers_the_known_shift(stereo_sequence):
    left, right = _pair(stereo_sequence)
    out, state = SGBMMethod(max_disp=16).step(left, right, None)
    d = out.disparity
    assert state is None
    assert d.shape == (48, 64) and d.dtype == np.float32
    valid = d > 0
    assert abs(float(np.median(d[valid])) - stereo_sequence.disparity) <= 1.0
    # most pixels to the right of the search band are within 1 px of the truth
    assert np.mean(np.abs(d[:, 16:] - stereo_sequence.disparity) <= 1.0) > 0.9
    assert out.info["num_disparities"] == 16
    assert out.info["valid_fraction"] == pytest.approx(valid.mean(), abs=1e-6)


def test_sgbm_left_band_is_invalid_without_fill_and_filled_with_it(stereo_sequence):
    left, right = _pair(stereo_sequence)
    raw = SGBMMethod(max_disp=16).step(left, right, None)[0].disparity
    assert np.all(raw[:, :15] == 0)  # no match can be searched there
    filled = SGBMMethod(max_disp=16, fill=True).step(left, right, None)[0].disparity
    assert np.all(filled > 0)
    np.testing.assert_allclose(np.median(filled[:, :15]), stereo_sequence.disparity, atol=1.0)
    # filling never changes a valid pixel
    np.testing.assert_array_equal(filled[raw > 0], raw[raw > 0])


def test_sgbm_rejects_bad_images():
    m = SGBMMethod()
    with pytest.raises(ValueError, match=r"\[8, 8\]"):
        m.step(np.zeros((8, 8), np.uint8), np.zeros((8, 8), np.uint8), None)
    with pytest.raises(ValueError, match="differ"):
        m.step(np.zeros((8, 8, 3), np.uint8), np.zeros((8, 9, 3), np.uint8), None)
    with pytest.raises(ValueError, match="odd"):
        SGBMMethod(block_size=4)
    # float in [0, 1], 16-bit, a list, a torch tensor: a ValueError naming the argument
    img = np.zeros((8, 32, 3), np.uint8)
    for bad, what in ((img.astype(np.float32) / 255, r"\[8, 32, 3\] float32"), (img.astype(np.uint16), "uint16"),
                      (img.tolist(), "got list")):
        with pytest.raises(ValueError, match=f"SGBMMethod.step: left must be .*{what}"):
            m.step(bad, img, None)
    # OpenCV asserts, or crashes the process, on images no wider than its 16 disparities
    for width in (8, 15, 16):
        with pytest.raises(ValueError, match=f"images must be wider than 16 px, got {width}"):
            m.step(img[:, :width].copy(), img[:, :width].copy(), None)
    assert m.step(img[:, :17].copy(), img[:, :17].copy(), None)[0].disparity.shape == (8, 17)


def test_fill_invalid_rows_takes_the_background_neighbour():
    d = np.array(
        [
            [0, 3, 0, 0, 5, 0],  # inner hole between 3 and 5 -> 3; borders from the only side
            [2, 0, 1, 0, 0, 0],
            [0, 0, 0, 0, 0, 0],  # nothing valid: stays invalid
            [7, 0, 0, 0, 0, 4],
        ],
        dtype=np.float32,
    )
    expected = np.array(
        [[3, 3, 3, 3, 5, 5], [2, 1, 1, 1, 1, 1], [0, 0, 0, 0, 0, 0], [7, 4, 4, 4, 4, 4]], dtype=np.float32
    )
    np.testing.assert_array_equal(fill_invalid_rows(d), expected)


def test_sgbm_describe_names_the_penalties():
    desc = SGBMMethod(block_size=3).describe()
    assert desc["name"] == "sgbm" and desc["P1"] == 8 * 3 * 9 and desc["P2"] == 32 * 3 * 9


# ---------------------------------------------------------------- registry


def test_create_method_builds_sgbm_lazily_with_options():
    m = create_method("sgbm", max_disp=32, fill=True)
    assert isinstance(m, SGBMMethod) and m.max_disp == 32 and m.fill
    assert m.temporal is False
    assert isinstance(m, registry.StereoMethod)


def test_unknown_method_and_unknown_option_are_one_line_errors():
    with pytest.raises(InputError, match=r"unknown method 'nope'; available: .*sgbm"):
        create_method("nope")
    with pytest.raises(InputError, match=r"method 'sgbm' does not take --weights"):
        create_method("sgbm", weights="x.pt")


def test_register_refuses_duplicates_and_loads_string_factories(monkeypatch):
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    with pytest.raises(ValueError, match="already registered"):
        register_method("sgbm", lambda: None, "dup")
    register_method("lazy-sgbm", "tcstereo_cli.methods.sgbm:create", "via string", options=("max_disp",))
    assert isinstance(create_method("lazy-sgbm", max_disp=16), SGBMMethod)
    register_method("broken", "tcstereo_cli.methods.does_not_exist:create", "missing module")
    with pytest.raises(InputError, match="method 'broken' is not available"):
        create_method("broken")
    assert not registry.method_available("broken")
    assert registry.available_methods()["lazy-sgbm"] == "via string"


def test_default_method_follows_the_shipped_weights(monkeypatch):
    from tcstereo_cli.methods import tcstereo

    monkeypatch.setattr(tcstereo, "has_default_weights", lambda: True)
    assert default_method() == "tcstereo"
    monkeypatch.setattr(tcstereo, "has_default_weights", lambda: False)
    assert default_method() == "sgbm"

    def broken() -> bool:
        raise NotImplementedError

    monkeypatch.setattr(tcstereo, "has_default_weights", broken)
    assert default_method() == "sgbm"


def test_method_output_defaults_to_empty_info():
    out = MethodOutput(np.zeros((2, 3), np.float32))
    assert out.info == {}


def test_threads_sharing_one_sgbm_method_get_their_own_matcher() -> None:
    """OpenCV's matcher keeps its work buffers, so one matcher shared by threads gave 4-15 of 160
    maps wrong (four threads on one method). Each thread now builds its own; one thread reuses its."""
    import threading

    method = SGBMMethod(max_disp=32)
    seen: list[object] = []
    threads = [threading.Thread(target=lambda: seen.extend([method._matcher(32), method._matcher(32)])) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert seen[0] is seen[1] and seen[2] is seen[3] and seen[0] is not seen[2]
