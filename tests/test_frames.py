"""io/frames.py and io/video.py: image folders, globs, videos, and their faults."""

import re
import subprocess

import cv2
import numpy as np
import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.io.frames import (
    HalfFrameSource,
    ImageFilesSource,
    SampleRange,
    check_stereo_pair,
    open_frames,
    open_stereo,
    read_rgb,
    timestamps_from_names,
    to_rgb_uint8,
)
from tcstereo_cli.io.video import VideoWriter, probe_video, read_video_frames

H, W = 32, 48


def _rgb(seed: int, h: int = H, w: int = W) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(h, w, 3), dtype=np.uint8)


def _save_rgb(path, rgb):
    assert cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def _smooth(i: int, h: int = H, w: int = W) -> np.ndarray:
    """A smooth frame that survives H.264 well: gradients plus a per-frame offset."""
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([x * 4 + 20, y * 5 + 30, np.full_like(x, 60 + 40 * i)], axis=-1).astype(np.uint8)


def test_folder_natural_order_and_rgb_conversion(tmp_path):
    a, b = _rgb(0), _rgb(1)
    _save_rgb(tmp_path / "10.png", a)
    _save_rgb(tmp_path / "2.png", b)
    gray = np.arange(H * W, dtype=np.uint8).reshape(H, W)
    cv2.imwrite(str(tmp_path / "1.png"), gray)
    (tmp_path / "notes.txt").write_text("not an image")
    src = open_frames(tmp_path)
    assert len(src) == 3 and src.size == (H, W) and src.timestamps is None
    assert [src.name(i) for i in range(3)] == ["1.png", "2.png", "10.png"]
    frames = list(src.iter_frames())
    assert [i for i, _ in frames] == [0, 1, 2]
    assert all(f.dtype == np.uint8 and f.shape == (H, W, 3) for _, f in frames)
    np.testing.assert_array_equal(frames[0][1], np.repeat(gray[:, :, None], 3, axis=2))
    np.testing.assert_array_equal(frames[1][1], b)
    np.testing.assert_array_equal(frames[2][1], a)
    assert [i for i, _ in src.iter_frames(start=1, stride=2)] == [1]
    assert [i for i, _ in src.iter_frames(stop=2)] == [0, 1]


def test_rgba_and_16bit_images(tmp_path):
    rgb = _rgb(2, 4, 5)
    bgra = np.concatenate([cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), np.full((4, 5, 1), 7, np.uint8)], axis=2)
    cv2.imwrite(str(tmp_path / "a.png"), bgra)
    np.testing.assert_array_equal(read_rgb(tmp_path / "a.png"), rgb)
    g16 = np.array([[0, 257, 65535, 32896]], dtype=np.uint16)  # -> 0, 1, 255, 128
    cv2.imwrite(str(tmp_path / "b.png"), g16)
    out = read_rgb(tmp_path / "b.png")
    np.testing.assert_array_equal(out[..., 0], [[0, 1, 255, 128]])
    np.testing.assert_array_equal(out[..., 2], out[..., 0])


def _gray16(path, values) -> None:
    assert cv2.imwrite(str(path), np.asarray(values, dtype=np.uint16))


def test_a_sample_range_maps_its_white_level_to_255_and_counts_what_it_clips():
    twelve = SampleRange(12)
    # round(v * 255 / 4095): 0, 1365 = 4095 / 3 -> 85, 2048 -> 127.53 -> 128, 4095 -> 255
    out = twelve.to_uint8(np.array([[0, 1365, 2048, 4095]], np.uint16), "a.png (frame 0)")
    np.testing.assert_array_equal(out, [[0, 85, 128, 255]])
    assert (twelve.peak, twelve.clipped) == (4095, 0)
    out = twelve.to_uint8(np.array([[5000, 100]], np.uint16), "b.png (frame 1)")  # above white: set to white
    np.testing.assert_array_equal(out, [[255, 6]])  # 100 * 255 / 4095 = 6.23
    assert (twelve.peak, twelve.clipped, twelve.first_clipped) == (5000, 1, "b.png (frame 1)")
    # the full range, as before: (v * 255 + 32767) // 65535
    np.testing.assert_array_equal(SampleRange().to_uint8(np.array([4095, 65535], np.uint16), "c"), [16, 255])


def test_twelve_bit_samples_in_16_bit_files_use_the_range_frame_0_shows(tmp_path):
    """A 12-bit camera's frames saved as 16-bit PNGs (samples 0..4095) are not left nearly black."""
    _gray16(tmp_path / "000000.png", [[0, 1365, 4000, 100]])
    _gray16(tmp_path / "000001.png", [[4095, 2048, 0, 0]])
    src = open_frames(tmp_path)
    assert src.samples is not None and (src.samples.bits, src.samples.auto, src.samples.peak) == (12, True, 4000)
    frames = dict(src.iter_frames())
    np.testing.assert_array_equal(frames[0][..., 0], [[0, 85, 249, 6]])  # 4000 * 255 / 4095 = 249.08
    np.testing.assert_array_equal(frames[1][..., 1], [[255, 128, 0, 0]])
    assert src.samples.clipped == 0
    # each depth auto picks, by frame 0's largest sample
    for peak, bits in ((255, 8), (256, 10), (1023, 10), (1024, 12), (4096, 16), (20000, 16)):
        d = tmp_path / f"peak{peak}"
        d.mkdir()
        _gray16(d / "0.png", [[peak, 0]])
        assert open_frames(d).samples.bits == bits, peak
    eight = tmp_path / "eight"
    eight.mkdir()
    _save_rgb(eight / "0.png", _rgb(1, 2, 2))
    assert open_frames(eight).samples is None


def test_both_views_share_one_range_and_the_bit_depth_can_be_given(tmp_path):
    (tmp_path / "l").mkdir()
    (tmp_path / "r").mkdir()
    _gray16(tmp_path / "l" / "0.png", [[1000, 0]])  # alone: 10-bit
    _gray16(tmp_path / "r" / "0.png", [[3000, 0]])  # alone: 12-bit
    left, right = open_stereo(tmp_path / "l", tmp_path / "r")
    assert left.samples is right.samples and left.samples.bits == 12
    np.testing.assert_array_equal(next(left.iter_frames())[1][0, :, 0], [62, 0])  # 1000 * 255 / 4095 = 62.27
    left, _ = open_stereo(tmp_path / "l", tmp_path / "r", bit_depth=16)
    assert not left.samples.auto
    np.testing.assert_array_equal(next(left.iter_frames())[1][0, :, 0], [4, 0])  # 1000 * 255 / 65535 = 3.89
    # the refusal names the file with its folder (the right view's, whose sample it is)
    with pytest.raises(InputError, match=rf"^--bit-depth 10: the first frame used, {re.escape(str(tmp_path / 'r' / '0.png'))}, "
                                         r"holds the sample 3000, above the 10-bit white level 1023$"):
        open_stereo(tmp_path / "l", tmp_path / "r", bit_depth=10)
    for view in ("a", "b"):
        (tmp_path / view).mkdir()
        _save_rgb(tmp_path / view / "0.png", _rgb(3))
    with pytest.raises(InputError, match="--bit-depth 12: .*a holds 8-bit frames; the option is for 16-bit image files"):
        open_stereo(tmp_path / "a", tmp_path / "b", bit_depth=12)


def test_a_gray16_video_of_ten_bit_samples_uses_the_range_frame_0_shows(tmp_path):
    """A lossless FFV1 recording of a 10-bit camera (gray16le, samples 0..1023): ffmpeg's own
    conversion keeps the top 8 bits (1000 -> 3); the samples are scaled as 16-bit images' are."""
    frames = tmp_path / "frames"
    frames.mkdir()
    _gray16(frames / "000000.png", [[0, 1000], [512, 100]])
    _gray16(frames / "000001.png", [[1023, 0], [0, 2000]])  # above 10 bits: clipped, counted
    _ffmpeg("-i", str(frames / "%06d.png"), "-c:v", "ffv1", "-pix_fmt", "gray16le", str(tmp_path / "g16.mkv"))
    src = open_frames(tmp_path / "g16.mkv")
    assert src.info.pix_fmt == "gray16le" and src.info.wide
    assert (src.samples.bits, src.samples.auto, src.samples.peak) == (10, True, 1000)
    got = dict(src.iter_frames())
    # round(v * 255 / 1023): 1000 -> 249.27, 512 -> 127.6, 100 -> 24.9
    np.testing.assert_array_equal(got[0][..., 0], [[0, 249], [128, 25]])
    np.testing.assert_array_equal(got[1], np.repeat(np.array([[255, 0], [0, 255]], np.uint8)[..., None], 3, 2))
    assert src.samples.clipped == 1 and src.samples.first_clipped == f"{tmp_path / 'g16.mkv'} frame 1"
    (tmp_path / "copy.mkv").write_bytes((tmp_path / "g16.mkv").read_bytes())
    full, _ = open_stereo(tmp_path / "g16.mkv", tmp_path / "copy.mkv", bit_depth=16)
    np.testing.assert_array_equal(next(full.iter_frames())[1][..., 0], [[0, 4], [2, 0]])  # v * 255 / 65535
    # an 8-bit video has no 16-bit samples to range
    with VideoWriter(tmp_path / "a.mp4") as vw:
        vw.write(np.zeros((48, 64, 3), np.uint8))
    (tmp_path / "b.mp4").write_bytes((tmp_path / "a.mp4").read_bytes())
    with pytest.raises(InputError, match=r"--bit-depth 12: .*a\.mp4 is a yuv420p video, whose samples ffmpeg scales "
                                         r"itself; the option is for 16-bit image files, videos \(gray16, rgb48\)"):
        open_stereo(tmp_path / "a.mp4", tmp_path / "b.mp4", bit_depth=12)


def test_sixteen_bit_images_with_alpha_range_their_colour_samples_only(tmp_path):
    """12-bit colour samples with an opaque alpha (65535) in 16-bit RGBA PNGs: the alpha made
    the depth 16 (frames nearly black) and refused --bit-depth 12."""
    for view, top in (("l", 4000), ("r", 2048)):
        (tmp_path / view).mkdir()
        bgra = np.array([[[0, 1365, top, 65535], [100, 0, 0, 65535]]], np.uint16)
        assert cv2.imwrite(str(tmp_path / view / "000000.png"), bgra)
    left, right = open_stereo(tmp_path / "l", tmp_path / "r")
    assert (left.samples.bits, left.samples.auto, left.samples.peak) == (12, True, 4000)
    np.testing.assert_array_equal(next(left.iter_frames())[1], [[[249, 85, 0], [0, 0, 6]]])  # RGB of the BGR
    left, _ = open_stereo(tmp_path / "l", tmp_path / "r", bit_depth=12)
    assert left.samples.clipped == 0 and next(right.iter_frames())[1][0, 0, 0] == 128
    # gray + alpha, as (H, W, 2)
    twelve = SampleRange(12)
    out = to_rgb_uint8(np.array([[[4095, 65535], [1365, 65535]]], np.uint16), "g.png (frame 0)", twelve)
    np.testing.assert_array_equal(out, [[[255] * 3, [85] * 3]])
    assert (twelve.peak, twelve.clipped) == (4095, 0)


def test_numbered_folders_with_a_frame_missing_inside_are_paired_by_number(tmp_path):
    """``rm right/000002.png``: by position every later pair was wrong, and the error suggested
    --end 5, which paired them wrongly too; the numbers in the names pair them."""
    rng = np.random.default_rng(7)
    images = [rng.integers(0, 255, (12, 16), dtype=np.uint8) for _ in range(6)]
    for view, name, keep in (("left", "left_{:04d}.png", range(6)), ("right", "frame_{}.png", (0, 1, 3, 4, 5))):
        (tmp_path / view).mkdir()
        for k in keep:  # the right view's image k is the left one's, inverted: both must be frame k
            cv2.imwrite(str(tmp_path / view / name.format(k)), images[k] if view == "left" else 255 - images[k])
    left, right = open_stereo(tmp_path / "left", tmp_path / "right")
    assert len(left) == len(right) == 5
    assert [left.name(i) for i in range(5)] == [f"left_{k:04d}.png" for k in (0, 1, 3, 4, 5)]
    for (_, l_img), (_, r_img), k in zip(left.iter_frames(), right.iter_frames(), (0, 1, 3, 4, 5)):
        np.testing.assert_array_equal(l_img[:, :, 0], images[k])
        np.testing.assert_array_equal(r_img[:, :, 0], 255 - images[k])
    assert left.warnings == [f"1 of 6 frames of {tmp_path / 'left'} and 0 of 5 of {tmp_path / 'right'} have no frame "
                             "of the other view with their number (e.g. left left_0002.png) and are left out; the 5 pairs "
                             "are numbered 0-4"]
    # the views as opened (as `tcstereo bench` checks them): the error names the gap, not --end
    with pytest.raises(InputError, match=r"has 6 frames but right .*right has 5 \(their file names part at frame 2, "
                                         r"left_0002\.png and frame_3\.png: a frame is missing inside one view\)$"):
        check_stereo_pair(open_frames(tmp_path / "left"), open_frames(tmp_path / "right"), end=None)
    # a view that starts later pairs by number too; views of the same numbers are left as they are
    (tmp_path / "late").mkdir()
    for k in (2, 3, 4, 5):
        cv2.imwrite(str(tmp_path / "late" / f"{k:06d}.png"), 255 - images[k])
    left, right = open_stereo(tmp_path / "left", tmp_path / "late")
    assert [right.name(i) for i in range(4)] == [f"{k:06d}.png" for k in (2, 3, 4, 5)]
    np.testing.assert_array_equal(next(left.iter_frames())[1][:, :, 0], images[2])
    (tmp_path / "same").mkdir()
    for k in range(6):
        cv2.imwrite(str(tmp_path / "same" / f"{k:06d}.png"), images[k])
    both = open_stereo(tmp_path / "left", tmp_path / "same")
    assert [type(v) for v in both] == [ImageFilesSource] * 2 and both[0].warnings == []
    # views numbered without gaps stay paired in order, whatever their numbers (each camera may count from its own start)
    (tmp_path / "from1").mkdir()
    for k in range(6):
        cv2.imwrite(str(tmp_path / "from1" / f"{k + 1:06d}.png"), images[k])
    both = open_stereo(tmp_path / "left", tmp_path / "from1")
    assert [type(v) for v in both] == [ImageFilesSource] * 2 and both[1].name(0) == "000001.png"
    # a gap in each view, of one length or not: the frames both have, by number
    for name, left_keep, right_keep, paired in (("even", (0, 1, 3, 4, 5), (0, 1, 2, 4, 5), (0, 1, 4, 5)),
                                                ("uneven", (0, 1, 3, 4, 5), (0, 2, 3, 4), (0, 3, 4))):
        for view, keep in (("l", left_keep), ("r", right_keep)):
            (tmp_path / name / view).mkdir(parents=True)
            for k in keep:
                cv2.imwrite(str(tmp_path / name / view / f"{k:06d}.png"), images[k])
        left, right = open_stereo(tmp_path / name / "l", tmp_path / name / "r")
        assert [left.input_index(i) for i in range(len(left))] == list(paired), name
        assert [right.name(i) for i in range(len(right))] == [f"{k:06d}.png" for k in paired], name


def test_a_broken_link_among_the_frames_is_refused_by_name(tmp_path):
    """It was counted as a frame: "left has 5 frames but right has 4", the link unnamed."""
    for k in (0, 2):
        _save_rgb(tmp_path / f"{k:06d}.png", _rgb(k))
    (tmp_path / "000001.png").symlink_to("gone.png")
    with pytest.raises(InputError) as err:
        open_frames(tmp_path)
    assert str(err.value) == f"{tmp_path / '000001.png'}: is a broken symbolic link (to gone.png), not an image file"


def test_webp_and_netpbm_images_are_read_and_other_files_are_named(tmp_path):
    rgb = _rgb(4)
    gray = rgb[:, :, 1].copy()
    binary = np.where(gray > 127, 255, 0).astype(np.uint8)
    assert cv2.imwrite(str(tmp_path / "0.webp"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_WEBP_QUALITY, 101])
    _save_rgb(tmp_path / "1.ppm", rgb)
    _save_rgb(tmp_path / "2.pnm", rgb)
    assert cv2.imwrite(str(tmp_path / "3.pgm"), gray) and cv2.imwrite(str(tmp_path / "4.pbm"), binary)
    for name in ("notes.txt", "Thumbs.db", ".DS_Store"):
        (tmp_path / name).write_text("not an image")
    (tmp_path / "sub").mkdir()
    src = open_frames(tmp_path)
    assert [src.name(i) for i in range(len(src))] == ["0.webp", "1.ppm", "2.pnm", "3.pgm", "4.pbm"]
    frames = [img for _, img in src.iter_frames()]
    for got, want in zip(frames, (rgb, rgb, rgb, gray, binary)):
        np.testing.assert_array_equal(got, want if want.ndim == 3 else np.repeat(want[:, :, None], 3, axis=2))
    assert src.warnings == [f"{tmp_path}: 2 files that are not images (.png .jpg .jpeg .bmp .tif .tiff .webp .ppm "
                            ".pgm .pnm .pbm) are left out, e.g. Thumbs.db"]
    assert open_frames(str(tmp_path / "*.p?m")).warnings == []
    (tmp_path / "Thumbs.db").unlink()  # one file: "1 file that is not images (...) is left out", not "are"
    assert open_frames(tmp_path).warnings == [f"{tmp_path}: 1 file that is not images (.png .jpg .jpeg .bmp .tif "
                                              ".tiff .webp .ppm .pgm .pnm .pbm) is left out, e.g. notes.txt"]


def test_a_multi_page_tiff_is_refused(tmp_path):
    pages = [np.full((H, W), 40 * k, np.uint8) for k in range(6)]
    for view in ("stack_left", "stack_right"):
        assert cv2.imwritemulti(str(tmp_path / f"{view}.tif"), pages)
    with pytest.raises(InputError, match=r"stack_left\.tif: holds 6 pages \(images\) \(frame 0\); only single-image "
                                         r"files are read: split it into a folder of images, one per frame$"):
        open_stereo(tmp_path / "stack_left.tif", tmp_path / "stack_right.tif")
    assert cv2.imwrite(str(tmp_path / "one.tif"), pages[3])
    np.testing.assert_array_equal(next(open_frames(tmp_path / "one.tif").iter_frames())[1][:, :, 0], pages[3])


def test_a_jpeg_s_exif_orientation_is_not_applied_and_said(tmp_path):
    """Pillow writes an 8x6 JPEG that asks to be shown turned by 90 degrees (Orientation 6)."""
    from PIL import Image

    (tmp_path / "turned").mkdir()
    (tmp_path / "plain").mkdir()
    exif = Image.Exif()
    exif[0x0112] = 6
    picture = Image.fromarray(_rgb(5, 6, 8))
    for k in range(2):
        picture.save(tmp_path / "turned" / f"{k:06d}.jpg", exif=exif)
        picture.save(tmp_path / "plain" / f"{k:06d}.jpg")
    src = open_frames(tmp_path / "turned")
    assert src.size == (6, 8) and next(src.iter_frames())[1].shape == (6, 8, 3)  # as stored, not turned
    assert src.warnings == [f"{tmp_path / 'turned' / '000000.jpg'}: its EXIF Orientation 6 asks for it to be shown "
                            "turned by 90 degrees; the images are read as stored (8x6), the pixels a calibration of "
                            "the camera describes (cv2.imread turns them by default, so a calibration made from "
                            "images it read may describe the turned pixels)"]
    assert open_frames(tmp_path / "plain").warnings == []


def test_a_later_frame_brighter_than_the_range_is_clipped_and_counted(tmp_path):
    _gray16(tmp_path / "0.png", [[4000, 0]])
    _gray16(tmp_path / "1.png", [[40000, 2048]])
    src = open_frames(tmp_path)
    np.testing.assert_array_equal(dict(src.iter_frames())[1][0, :, 0], [255, 128])
    assert src.samples.clipped == 1 and src.samples.first_clipped.endswith("1.png (frame 1)")


def test_glob_pattern(tmp_path):
    for i in (3, 1, 20):
        _save_rgb(tmp_path / f"f{i}.png", _rgb(i))
    _save_rgb(tmp_path / "other.jpg", _rgb(9))
    src = open_frames(str(tmp_path / "f*.png"))
    assert [src.name(i) for i in range(len(src))] == ["f1.png", "f3.png", "f20.png"]
    np.testing.assert_array_equal(next(src.iter_frames(start=2))[1], _rgb(20))
    with pytest.raises(InputError, match="pattern matches no image files"):
        open_frames(str(tmp_path / "g*.png"))


def test_corrupt_image_names_file_and_frame(tmp_path):
    left = tmp_path / "left"
    left.mkdir()
    for i in range(3):
        _save_rgb(left / f"{i:06d}.png", _rgb(i))
    (left / "000002.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    src = open_frames(left)
    it = src.iter_frames()
    assert next(it)[0] == 0 and next(it)[0] == 1
    with pytest.raises(InputError, match=r"left/000002\.png: cannot decode image \(frame 2\): it holds no PNG chunk "
                                          r"at byte 8$"):
        next(it)


def test_size_change_mid_sequence(tmp_path):
    _save_rgb(tmp_path / "0.png", _rgb(0))
    _save_rgb(tmp_path / "1.png", _rgb(1, H, W + 2))
    with pytest.raises(InputError, match=r"1\.png: image is 50x32 but the first frame used, 0\.png, is 48x32 \(frame 1\)"):
        list(open_frames(tmp_path).iter_frames())


def test_missing_and_empty_and_unsupported(tmp_path):
    with pytest.raises(InputError, match="no such file or folder"):
        open_frames(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"empty: folder contains no images \(\.png"):
        open_frames(tmp_path / "empty")
    (tmp_path / "x.csv").write_text("1,2")
    with pytest.raises(InputError, match="unsupported file type '.csv'"):
        open_frames(tmp_path / "x.csv")


def test_check_stereo_pair(tmp_path):
    for side, n, w in (("l", 2, W), ("r", 3, W), ("s", 2, W + 2)):
        (tmp_path / side).mkdir()
        for i in range(n):
            _save_rgb(tmp_path / side / f"{i}.png", _rgb(i, H, w))
    left, right, small = (open_frames(tmp_path / s) for s in "lrs")
    check_stereo_pair(left, left)
    with pytest.raises(InputError, match=r"left .*/l has 2 frames but right .*/r has 3"):
        check_stereo_pair(left, right)
    with pytest.raises(InputError, match=r"left .*/l frames are 48x32 but right .*/s frames are 50x32"):
        check_stereo_pair(left, small)


def test_a_variable_frame_rate_video_gives_each_recorded_frame_once(tmp_path):
    """Five frames of brightness 40, 80, ..., 200, with a 1 s gap before the fourth: the fourth
    frame read is the fourth recorded, not the third repeated to fill the gap."""
    import subprocess

    import imageio_ffmpeg

    for k in range(5):
        cv2.imwrite(str(tmp_path / f"{k:06d}.png"), np.full((48, 64, 3), 40 + 40 * k, np.uint8))
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", "-framerate", "10", "-i",
                    str(tmp_path / "%06d.png"), "-vf", "setpts='(N*0.1+if(gte(N,3),1.0,0))/TB'", "-fps_mode", "vfr",
                    "-c:v", "libx264", "-pix_fmt", "yuv420p", str(tmp_path / "vfr.mp4")], check=True)
    src = open_frames(tmp_path / "vfr.mp4")
    means = [float(img.mean()) for _, img in src.iter_frames()]
    assert len(means) == 5
    np.testing.assert_allclose(means, [40, 80, 120, 160, 200], atol=3)
    # its times are the recorded ones, and the gap is named (a dropped frame shifts the pairs of two videos)
    np.testing.assert_allclose(src.timestamps, [0.0, 0.1, 0.2, 1.3, 1.4], atol=1e-6)
    (note,) = src.warnings
    assert "vfr.mp4: frame 3 comes 1.100 s after frame 2, where frames are 0.100 s apart (1 such gap): frames" in note


def test_two_videos_are_paired_by_time_when_one_dropped_a_frame(tmp_path):
    """Five frames of brightness 40, 80, ..., 200 at 10 fps; the right video lost the third (its
    times 0, 0.1, 0.3, 0.4). By index the last two pairs would be 160/200 with 200 and none; by
    time the four frames both have pair up, and the one left out is named."""
    for k in range(5):
        cv2.imwrite(str(tmp_path / f"{k:06d}.png"), np.full((48, 64, 3), 40 + 40 * k, np.uint8))
    frames = ["-framerate", "10", "-i", str(tmp_path / "%06d.png")]
    codec = ["-fps_mode", "vfr", "-c:v", "libx264", "-pix_fmt", "yuv420p"]
    _ffmpeg(*frames, *codec, str(tmp_path / "left.mp4"))
    _ffmpeg(*frames, "-vf", r"select='not(eq(n\,2))'", *codec, str(tmp_path / "right.mp4"))
    left, right = open_stereo(tmp_path / "left.mp4", tmp_path / "right.mp4")
    assert len(left) == len(right) == 4
    means = [[float(img.mean()) for _, img in view.iter_frames()] for view in (left, right)]
    np.testing.assert_allclose(means, [[40, 80, 160, 200]] * 2, atol=3)
    np.testing.assert_allclose(left.timestamps, [0.0, 0.1, 0.3, 0.4], atol=1e-6)
    assert [left.name(i) for i in range(4)] == [f"left.mp4 frame {k}" for k in (0, 1, 3, 4)]
    assert any("right.mp4: frame 2 comes 0.200 s after frame 1" in w for w in right.warnings)
    assert any(w.startswith("1 of 5 frames of ") and "and 0 of 4 of " in w and "are left out" in w
               for w in left.warnings)
    # two videos without a gap are taken as they are, frame by frame
    (tmp_path / "copy.mp4").write_bytes((tmp_path / "left.mp4").read_bytes())
    both = open_stereo(tmp_path / "left.mp4", tmp_path / "copy.mp4")
    assert [type(v).__name__ for v in both] == ["VideoFileSource"] * 2 and both[0].warnings == []


def test_a_video_whose_frames_change_size_is_refused(tmp_path):
    """ffmpeg scales later frames to the first one's size; the frames are not the recorded ones."""
    parts = []
    for k, (h, w) in enumerate(((48, 64), (36, 48))):
        part = tmp_path / f"part{k}.avi"
        frames = tmp_path / f"f{k}"
        frames.mkdir()
        for i in range(3):
            _save_rgb(frames / f"{i:06d}.png", _rgb(i, h, w))
        _ffmpeg("-framerate", "10", "-i", str(frames / "%06d.png"), "-c:v", "mjpeg", str(part))
        parts.append(part)
    listing = tmp_path / "parts.txt"
    listing.write_text("".join(f"file '{p}'\n" for p in parts))
    _ffmpeg("-f", "concat", "-safe", "0", "-i", str(listing), "-c", "copy", str(tmp_path / "both.avi"))
    with pytest.raises(InputError, match=r"both\.avi: frame 3 is 48x36 but the first frame is 64x48$"):
        open_frames(tmp_path / "both.avi")


def _ffmpeg(*args: str) -> None:
    import imageio_ffmpeg

    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", "-y", *args], check=True)


def _clip(path, n: int = 4, fps: int = 10, **codec: str):
    """``n`` frames of :func:`_smooth` (blue level 60 + 40 i) written as ``path`` by ffmpeg."""
    frames = path.parent / f"{path.stem}-frames"
    frames.mkdir()
    for i in range(n):
        _save_rgb(frames / f"{i:06d}.png", _smooth(i))
    args = [x for kv in codec.items() for x in (f"-{kv[0]}", kv[1])]
    _ffmpeg("-framerate", str(fps), "-i", str(frames / "%06d.png"), *args, str(path))
    return path


def test_a_rotated_video_is_read_as_stored_and_says_so(tmp_path):
    """A phone's upright video asks to be shown turned; ffmpeg turned it by default, so the frames
    no longer matched the calibration (and a 180-degree turn swapped the views' geometry)."""
    base = _clip(tmp_path / "base.mp4", **{"c:v": "libx264", "pix_fmt": "yuv420p"})
    for turn in ("90", "180"):
        turned = tmp_path / f"turned{turn}.mp4"
        _ffmpeg("-display_rotation", turn, "-i", str(base), "-c", "copy", str(turned))
        src = open_frames(turned)
        assert src.size == (H, W) and src.info.rotation_deg == float(turn)
        got = [img for _, img in src.iter_frames()]
        assert len(got) == 4 and all(g.shape == (H, W, 3) for g in got)
        assert np.abs(got[1].astype(int) - _smooth(1)).mean() < 3.0  # not turned: the stored pixels
        (note,) = src.warnings
        assert note.startswith(f"{turned}: the file asks to be shown turned by {turn} degrees; its frames are read "
                               f"as stored ({W}x{H})")
    assert open_frames(base).warnings == []


def test_a_video_with_a_longer_audio_track_is_not_truncated_and_its_times_start_at_the_container_s(tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(6):
        _save_rgb(frames / f"{i:06d}.png", _smooth(i))
    with_audio = tmp_path / "audio.mp4"
    _ffmpeg("-framerate", "10", "-i", str(frames / "%06d.png"), "-f", "lavfi", "-i", "sine=frequency=440:duration=1",
            "-c:v", "libx264", "-pix_fmt", "yuv420p", "-c:a", "aac", str(with_audio))
    src = open_frames(with_audio)  # the 1 s of audio made the header announce 10 frames: "truncated"
    assert len(src) == 6 and len(list(src.iter_frames())) == 6 and src.info.announced_frames is None
    late = tmp_path / "late.mp4"
    _ffmpeg("-i", str(with_audio), "-an", "-c", "copy", "-output_ts_offset", "5", str(late))
    np.testing.assert_allclose(open_frames(late).timestamps, 5.0 + 0.1 * np.arange(6), atol=1e-6)


def test_decoding_errors_of_a_damaged_video_are_warned_about(tmp_path):
    clip = _clip(tmp_path / "clip.avi", n=4, **{"c:v": "mjpeg", "q:v": "3"})
    assert open_frames(clip).warnings == []
    data = bytearray(clip.read_bytes())
    start, end = data.rfind(b"\xff\xd8"), data.rfind(b"\xff\xd9")  # the last frame's JPEG
    middle = (start + end) // 2
    data[middle:middle + 60] = np.random.default_rng(0).integers(0, 256, 60, dtype=np.uint8).tobytes()
    damaged = tmp_path / "damaged.avi"
    damaged.write_bytes(bytes(data))
    src = open_frames(damaged)
    (note,) = src.warnings
    assert note.startswith(f"{damaged}: ffmpeg reported decoding errors (") and note.endswith("some frames may be damaged")


def test_video_write_then_read(tmp_path):
    frames = [_smooth(i) for i in range(4)]
    path = tmp_path / "clip.mp4"
    with VideoWriter(path, fps=5) as vw:
        for f in frames:
            vw.write(f)
    assert [p.name for p in tmp_path.iterdir()] == ["clip.mp4"]
    src = open_frames(path)
    assert len(src) == 4 and src.size == (H, W)
    np.testing.assert_allclose(src.timestamps, [0.0, 0.2, 0.4, 0.6])
    got = list(src.iter_frames())
    assert [i for i, _ in got] == [0, 1, 2, 3]
    for (_, g), f in zip(got, frames):
        assert g.dtype == np.uint8 and g.shape == (H, W, 3)
        assert np.abs(g.astype(int) - f).mean() < 3.0
    # the per-frame blue level (60 + 40 i) identifies the frame
    assert [int(round(g[..., 2].mean())) for _, g in got] == pytest.approx([60, 100, 140, 180], abs=3)
    assert [i for i, _ in src.iter_frames(start=1, stride=2)] == [1, 3]
    assert [i for i, _ in src.iter_frames(stop=2)] == [0, 1]


def test_video_writer_pads_odd_size_and_is_atomic(tmp_path):
    path = tmp_path / "odd.mp4"
    with VideoWriter(path, fps=10) as vw:
        vw.write(_smooth(0, 31, 47))
        with pytest.raises(ValueError, match="frame 1 is 32x48, the first frame was 31x47"):
            vw.write(_smooth(1))
    info = probe_video(path)
    assert (info.n_frames, info.size, info.fps) == (1, (32, 48), 10.0)
    first = next(read_video_frames(path))
    assert np.abs(first[:31, :47].astype(int) - _smooth(0, 31, 47)).mean() < 3.0
    # padding repeats the last row / column
    assert np.abs(first[31].astype(int) - first[30]).mean() < 3.0
    assert np.abs(first[:, 47].astype(int) - first[:, 46]).mean() < 3.0

    broken = tmp_path / "broken.mp4"
    with pytest.raises(RuntimeError, match="stop"):
        with VideoWriter(broken) as vw:
            vw.write(_smooth(0))
            raise RuntimeError("stop")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["odd.mp4"]


def test_empty_video_file_is_named_as_empty(tmp_path):
    (tmp_path / "empty.mp4").write_bytes(b"")
    with pytest.raises(InputError, match=r"empty\.mp4: the video file is empty$"):
        open_frames(tmp_path / "empty.mp4")


def test_truncated_video_is_rejected(tmp_path):
    import imageio_ffmpeg

    rng = np.random.default_rng(0)
    src = tmp_path / "noise.mp4"
    with VideoWriter(src, fps=10) as vw:
        for _ in range(20):
            vw.write(rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8))
    mkv = tmp_path / "noise.mkv"
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", "-i", str(src), "-c", "copy", str(mkv)], check=True)
    data = mkv.read_bytes()
    cut = tmp_path / "cut.mkv"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match=r"cut\.mkv: video is truncated: the header announces 20 frames but decoding stops at frame \d+"):
        open_frames(cut)
    garbage = tmp_path / "garbage.mp4"
    garbage.write_bytes(b"\x00" * 100)
    with pytest.raises(InputError, match=r"garbage\.mp4: cannot read video"):
        open_frames(garbage)


def test_video_stream_shorter_than_count_names_frame(tmp_path, monkeypatch):
    path = tmp_path / "clip.mp4"
    with VideoWriter(path, fps=5) as vw:
        for i in range(4):
            vw.write(_smooth(i))
    src = open_frames(path)
    from tcstereo_cli.io import frames as frames_module

    def two_frames(p):
        yield from (f for _, f in zip(range(2), read_video_frames(p)))

    monkeypatch.setattr(frames_module, "read_video_frames", lambda p, wide=False: (f for f in two_frames(p)))
    it = src.iter_frames()
    assert [next(it)[0], next(it)[0]] == [0, 1]
    with pytest.raises(InputError, match=r"clip\.mp4: video ended at frame 2, expected 4 frames"):
        next(it)


def test_half_frames_of_side_by_side_and_top_bottom_folders(tmp_path):
    left, right = [_rgb(10 + i) for i in range(3)], [_rgb(20 + i) for i in range(3)]
    for name, axis in (("sbs", 1), ("tb", 0)):
        (tmp_path / name).mkdir()
        for i in range(3):
            _save_rgb(tmp_path / name / f"{i}.png", np.concatenate([left[i], right[i]], axis=axis))
        lv, rv = open_stereo(tmp_path / name, None, name)
        assert len(lv) == len(rv) == 3 and lv.size == rv.size == (H, W)
        assert lv.name(1) == "1.png (left view)" and rv.name(1) == "1.png (right view)"
        assert lv.timestamps is None
        for (i, a), (j, b) in zip(lv.iter_frames(start=1), rv.iter_frames(start=1)):
            assert i == j and a.flags["C_CONTIGUOUS"]
            np.testing.assert_array_equal(a, left[i])
            np.testing.assert_array_equal(b, right[i])


def test_half_frames_of_a_video_and_their_faults(tmp_path):
    path = tmp_path / "sbs.mp4"
    with VideoWriter(path, fps=5) as vw:
        for i in range(3):
            vw.write(_smooth(i, H, 2 * W))
    whole = open_frames(path)
    lv, rv = open_stereo(path, None, "sbs")
    assert lv.size == (H, W) and lv.name(2) == "sbs.mp4 frame 2 (left view)"
    np.testing.assert_allclose(rv.timestamps, [0.0, 0.2, 0.4])
    for (_, f), (_, a), (_, b) in zip(whole.iter_frames(), lv.iter_frames(), rv.iter_frames()):
        np.testing.assert_array_equal(a, f[:, :W])  # the same decoded frame, cut in two
        np.testing.assert_array_equal(b, f[:, W:])
    (tmp_path / "odd").mkdir()
    _save_rgb(tmp_path / "odd" / "0.png", _rgb(0, H, 2 * W + 1))
    with pytest.raises(InputError, match=r"odd: frames are 97x32; a sbs stereo frame needs an even width"):
        open_stereo(tmp_path / "odd", None, "sbs")
    with pytest.raises(InputError, match=r"sbs\.mp4: no RIGHT view given \(or pass --stereo-layout sbs / tb"):
        open_stereo(path)
    with pytest.raises(InputError, match=r"--stereo-layout tb: .*sbs\.mp4 holds both views; give no RIGHT"):
        open_stereo(path, path, "tb")
    with pytest.raises(ValueError, match="layout sbs\\|tb"):
        HalfFrameSource(whole, "pair", "left")


@pytest.mark.parametrize(
    "names, seconds",
    [
        (["1305031102.175304.png", "1305031102.211214.png"], [1305031102.175304, 1305031102.211214]),
        (["1403636579763555584.png", "1403636579813555456.png"], [1403636579.763555584, 1403636579.813555456]),
        (["1403636579763555.png", "1403636579813555.png"], [1403636579.763555, 1403636579.813555]),  # us
        (["1403636579763.png", "1403636579813.png"], [1403636579.763, 1403636579.813]),  # ms
        (["100000000.png", "100000001.png"], [1e8, 1e8 + 1]),  # seconds from 1973
        (["0.000000.png", "0.033333.png"], [0.0, 0.033333]),  # relative seconds: a decimal point is a time
        (["000000.png", "000001.png"], None),  # frame numbers
        (["99999999.png", "100000000.png"], None),  # one of them a frame number
        (["12.5.png", "13.png"], None),  # not of one kind
        (["left_0001.png"], None),
        (["1.5.png", "1.50.png"], None),  # the same time twice
    ],
)
def test_timestamps_from_names(names, seconds):
    from pathlib import Path

    got = timestamps_from_names([Path(n) for n in names])
    if seconds is None:
        assert got is None
    else:
        np.testing.assert_allclose(got, seconds, rtol=0, atol=1e-6)


def test_images_named_by_time_are_ordered_by_it(tmp_path):
    for k, name in enumerate(("100.5", "100.25", "100.75")):  # natural sort: 100.5 before 100.25
        _save_rgb(tmp_path / f"{name}.png", _rgb(k))
    src = open_frames(tmp_path)
    assert [f.name for f in src.files] == ["100.25.png", "100.5.png", "100.75.png"]
    np.testing.assert_array_equal(src.timestamps, [100.25, 100.5, 100.75])
    np.testing.assert_array_equal(next(src.iter_frames())[1], _rgb(1))


def test_an_euroc_mav0_folder_holds_both_views_paired_by_time(tmp_path):
    """EuRoC names frames by nanoseconds; cam1 dropped the third frame, so the pairs are frames
    0, 1 and 3 of both cameras, in step."""
    rng = np.random.default_rng(5)
    times = [1403636579763555584 + 50_000_000 * k for k in range(4)]
    images = {cam: [rng.integers(0, 255, (12, 16), dtype=np.uint8) for _ in times] for cam in ("cam0", "cam1")}
    for cam, imgs in images.items():
        (tmp_path / "mav0" / cam / "data").mkdir(parents=True)
        for k, (t, img) in enumerate(zip(times, imgs)):
            if cam == "cam1" and k == 2:
                continue
            cv2.imwrite(str(tmp_path / "mav0" / cam / "data" / f"{t}.png"), img)
    left, right = open_stereo(tmp_path / "mav0")
    assert len(left) == len(right) == 3
    np.testing.assert_allclose(left.timestamps, np.array(times)[[0, 1, 3]] / 1e9)
    for (i, l_img), (_, r_img), k in zip(left.iter_frames(), right.iter_frames(), (0, 1, 3)):
        np.testing.assert_array_equal(l_img[:, :, 0], images["cam0"][k])
        np.testing.assert_array_equal(r_img[:, :, 0], images["cam1"][k])


def test_two_folders_named_by_time_are_paired_by_time(tmp_path):
    """The right camera dropped frame 2 and started one frame late: the pairs are frames 1 and 3
    of both, not left k with right k."""
    rng = np.random.default_rng(6)
    times = [1403636579763555584 + 50_000_000 * k for k in range(4)]
    images = [rng.integers(0, 255, (12, 16), dtype=np.uint8) for _ in times]
    for view, keep in (("left", (0, 1, 2, 3)), ("right", (1, 3))):
        (tmp_path / view).mkdir()
        for k in keep:  # the right view's image k is the left one's, inverted: both must be frame k
            cv2.imwrite(str(tmp_path / view / f"{times[k]}.png"), images[k] if view == "left" else 255 - images[k])
    left, right = open_stereo(tmp_path / "left", tmp_path / "right")
    assert len(left) == len(right) == 2
    for (_, l_img), (_, r_img), k in zip(left.iter_frames(), right.iter_frames(), (1, 3)):
        np.testing.assert_array_equal(l_img[:, :, 0], images[k])
        np.testing.assert_array_equal(r_img[:, :, 0], 255 - images[k])
    # folders named by frame number are still paired by position, and must match in length
    for view, n in (("l2", 3), ("r2", 2)):
        (tmp_path / view).mkdir()
        for k in range(n):
            cv2.imwrite(str(tmp_path / view / f"{k:06d}.png"), images[k])
    with pytest.raises(InputError, match=r"has 3 frames but right .* has 2 \(--end 2 uses the frames both have\)$"):
        open_stereo(tmp_path / "l2", tmp_path / "r2")


def test_two_folders_named_by_times_that_never_meet_are_refused_in_one_line(tmp_path):
    """The right view's times lie a minute after the left's: no pair (this raised IndexError)."""
    image = np.zeros((12, 16), np.uint8)
    for view, start in (("left", 1403636579763555584), ("right", 1403636639763555584)):
        (tmp_path / view).mkdir()
        for k in range(3):
            cv2.imwrite(str(tmp_path / view / f"{start + 50_000_000 * k}.png"), image)
    with pytest.raises(InputError, match=r"1403636579763555584\.png and .*1403636639763555584\.png: no frames "
                                         r"of the two views have the same time$"):
        open_stereo(tmp_path / "left", tmp_path / "right")


def test_pairs_that_cannot_be_views_of_one_rig_are_refused(tmp_path):
    (tmp_path / "l").mkdir()
    for i in range(2):
        _save_rgb(tmp_path / "l" / f"{i}.png", _rgb(i, H, W))
    with pytest.raises(InputError, match=r"LEFT and RIGHT are the same source \(.*l\): the two views"):
        open_stereo(tmp_path / "l", tmp_path / "l" / ".." / "l")
    with pytest.raises(InputError, match=r"missing\.bag: no such file or folder$"):
        open_stereo(tmp_path / "missing.bag")
    rng = np.random.default_rng(1)
    for name, fps in (("a.mp4", 10), ("b.mp4", 20), ("c.mp4", 10)):
        with VideoWriter(tmp_path / name, fps=fps) as vw:
            for _ in range(3):
                vw.write(rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8))
    with pytest.raises(InputError, match=r"a\.mp4 runs at 10 fps but right .*b\.mp4 at 20 fps"):
        open_stereo(tmp_path / "a.mp4", tmp_path / "b.mp4")
    left, right = open_stereo(tmp_path / "a.mp4", tmp_path / "c.mp4")
    assert len(left) == len(right) == 3


def test_a_video_ffmpeg_could_not_finish_is_not_put_in_place(tmp_path):
    """A full disk cuts the index an mp4 writes last, and ffmpeg tells the pipe nothing: the
    writer now opens its file before moving it into place, so an earlier video stays."""
    from types import SimpleNamespace

    from tcstereo_cli.errors import OutputError

    target = tmp_path / "v.mp4"
    target.write_bytes(b"the earlier video")
    vw = VideoWriter(target, fps=10)
    for i in range(3):
        vw.write(_smooth(i))
    gen = vw._gen

    def close_and_cut() -> None:
        gen.close()
        data = vw._tmp.read_bytes()
        vw._tmp.write_bytes(data[: len(data) // 2])

    vw._gen = SimpleNamespace(close=close_and_cut)
    with pytest.raises(OutputError, match=r"v\.mp4: ffmpeg did not finish the file \("):
        vw.close()
    assert target.read_bytes() == b"the earlier video" and [p.name for p in tmp_path.iterdir()] == ["v.mp4"]


def _rgb48_frames(folder, n: int = 2, top: int = 4000, h: int = 24, w: int = 32):
    """``n`` smooth colour 16-bit PNGs of 12-bit samples (at most ``top``), written as ``folder/%06d.png``;
    returns their ``[n, h, w, 3]`` RGB samples."""
    folder.mkdir()
    y, x = np.mgrid[0:h, 0:w]
    frames = np.stack([np.stack([x * top // (w - 1), y * top // (h - 1), np.full_like(x, 500 + 300 * i)], axis=-1)
                       for i in range(n)]).astype(np.uint16)
    for i, f in enumerate(frames):
        assert cv2.imwrite(str(folder / f"{i:06d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    return frames


@pytest.mark.parametrize("pix_fmt, tolerance", [("gbrp16le", 0), ("gbrap16le", 0), ("yuv444p16le", 1)])
def test_a_colour_ffv1_video_of_twelve_bit_samples_is_read_as_16_bit_words(tmp_path, pix_fmt, tolerance):
    """FFV1 stores ``-pix_fmt rgb48le`` as planar gbrp16le: it was read through rgb24, so 12-bit
    samples came out nearly black (4000 -> 15) and --bit-depth refused it; it is read as rgb48
    words and ranged as a 16-bit image is."""
    frames = _rgb48_frames(tmp_path / "frames")
    _ffmpeg("-i", str(tmp_path / "frames" / "%06d.png"), "-c:v", "ffv1", "-pix_fmt", pix_fmt, str(tmp_path / "v.mkv"))
    src = open_frames(tmp_path / "v.mkv")
    assert src.info.pix_fmt == pix_fmt and src.info.wide
    assert (src.samples.bits, src.samples.auto) == (12, True)
    got = np.stack([img for _, img in src.iter_frames()])
    want = (frames.astype(np.uint32) * 255 + 2047) // 4095  # round(v * 255 / 4095)
    assert int(np.abs(got.astype(int) - want).max()) <= tolerance
    (tmp_path / "copy.mkv").write_bytes((tmp_path / "v.mkv").read_bytes())
    left, _ = open_stereo(tmp_path / "v.mkv", tmp_path / "copy.mkv", bit_depth=12)  # was refused
    assert (left.samples.bits, left.samples.auto) == (12, False)


def test_the_first_frame_used_stands_for_the_frames(tmp_path):
    """With start 1, frame 1 gives the size every frame must have, the range of 16-bit samples and
    the EXIF orientation reported: frame 0 (another size, brighter, a turned JPEG) is not used."""
    from PIL import Image

    for view in ("l", "r"):
        (tmp_path / view).mkdir()
        _gray16(tmp_path / view / "000000.png", np.full((30, 40), 60000))  # another size, 16-bit samples
        _gray16(tmp_path / view / "000001.png", np.full((24, 32), 3000 if view == "r" else 2000))  # 12-bit samples
        _gray16(tmp_path / view / "000002.png", np.full((24, 32), 1000))
    left, _ = open_stereo(tmp_path / "l", tmp_path / "r")
    assert left.size == (30, 40) and left.samples.bits == 16
    with pytest.raises(InputError, match=r"000001\.png: image is 32x24 but the first frame used, 000000\.png, is 40x30"):
        list(left.iter_frames(1))
    left, right = open_stereo(tmp_path / "l", tmp_path / "r", start=1)
    assert left.size == right.size == (24, 32) and left.first == right.first == 1
    assert (left.samples.bits, left.samples.peak, left.samples.reference) == (12, 3000, str(tmp_path / "r" / "000001.png"))
    assert [float(img.mean()) for _, img in left.iter_frames(1)] == [125.0, 62.0]  # round(v * 255 / 4095)
    # views paired by number: the right camera started a frame later, so the pairs start at left frame 1
    (tmp_path / "r" / "000000.png").unlink()
    left, right = open_stereo(tmp_path / "l", tmp_path / "r")
    assert len(left) == 2 and left.size == (24, 32) and left.samples.bits == 12
    assert left.samples.reference == str(tmp_path / "r" / "000001.png")
    # a JPEG's orientation is that of the first frame used
    exif = Image.Exif()
    exif[0x0112] = 6
    (tmp_path / "j").mkdir()
    Image.fromarray(_rgb(1, 6, 8)).save(tmp_path / "j" / "000000.jpg", exif=exif)
    Image.fromarray(_rgb(2, 6, 8)).save(tmp_path / "j" / "000001.jpg")
    assert len(open_frames(tmp_path / "j").warnings) == 1
    assert open_frames(tmp_path / "j", first=1).warnings == []


def test_a_grey_view_beside_a_colour_one_is_matched_as_grey_and_said_once(tmp_path):
    """A grey left camera and a colour right one: the right frames are read as their luma, in all
    three channels (as the grey view's are), under their own names, with one warning naming both."""
    rgb = [_rgb(k) for k in range(2)]
    for view in ("grey", "colour"):
        (tmp_path / view).mkdir()
    for k, img in enumerate(rgb):
        assert cv2.imwrite(str(tmp_path / "grey" / f"{k:06d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
        _save_rgb(tmp_path / "colour" / f"{k:06d}.png", img)
    left, right = open_stereo(tmp_path / "grey", tmp_path / "colour")
    got = [img for _, img in right.iter_frames()]
    for k, img in enumerate(rgb):
        np.testing.assert_array_equal(got[k], np.repeat(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)[..., None], 3, 2))
    assert [right.name(k) for k in range(2)] == ["000000.png", "000001.png"]
    assert left.warnings == [] and right.warnings == [
        f"left {tmp_path / 'grey'} holds grey frames but right {tmp_path / 'colour'} colour ones: both views are read "
        "as grey, the right one's luma in all three channels, as a grey view matched against a colour one gives "
        "worse disparity"]
    swapped, grey = open_stereo(tmp_path / "colour", tmp_path / "grey")
    np.testing.assert_array_equal(next(swapped.iter_frames())[1], got[0])
    # views of the same kind are read as stored
    both = open_stereo(tmp_path / "colour", str(tmp_path / "colour" / "*.png"))
    np.testing.assert_array_equal(next(both[1].iter_frames())[1], rgb[0])


def test_dropped_frames_are_gaps_of_whole_intervals_in_a_steady_stream():
    from tcstereo_cli.io.frames import dropped_frames, usual_interval

    steady = np.array([0.0, 0.1, 0.2, 0.4, 0.5, 0.6])
    np.testing.assert_array_equal(dropped_frames(steady), [3])
    np.testing.assert_array_equal(dropped_frames([0.0, 0.1, 0.2, 1.3, 1.4]), [3])  # ten frames lost
    alternating = np.cumsum([0.0, 0.04, 0.16, 0.04, 0.16, 0.04, 0.16])
    assert usual_interval(np.diff(alternating)) == pytest.approx(0.04)  # the median, 0.1, is no interval
    assert dropped_frames(alternating).size == 0  # a variable rate: nothing dropped
    assert dropped_frames([0.0, 0.1, 0.2, 0.35, 0.45, 0.55]).size == 0  # one and a half intervals: no drop
    assert dropped_frames([0.0, 0.05, 0.1, 0.14, 0.2, 0.3, 0.32, 0.4]).size == 0  # wandering intervals
    assert dropped_frames([0.0]).size == dropped_frames([]).size == 0


def test_a_video_of_alternating_intervals_is_not_said_to_drop_frames(tmp_path):
    """Frames 0.04 s and 0.16 s apart in turn: the median of the intervals (0.100 s) was quoted
    as the frame interval and every long one called a dropped frame."""
    for k in range(7):
        cv2.imwrite(str(tmp_path / f"{k:06d}.png"), np.full((24, 32, 3), 40 + 30 * k, np.uint8))
    _ffmpeg("-framerate", "10", "-i", str(tmp_path / "%06d.png"), "-vf", "settb=1/1000,setpts='(floor(N/2)*0.2+mod(N,2)*0.04)/TB'",
            "-fps_mode", "vfr", "-enc_time_base", "1:1000", "-c:v", "libx264", "-pix_fmt", "yuv420p",
            str(tmp_path / "vfr.mp4"))
    src = open_frames(tmp_path / "vfr.mp4")
    np.testing.assert_allclose(np.diff(src.timestamps), [0.04, 0.16] * 3, atol=1e-3)
    assert src.warnings == [] and src.time_gaps().size == 0


def test_an_rgba_16_bit_tiff_is_read_without_libtiff_s_warnings(tmp_path, capfd):
    """cv2.imwrite's RGBA 16-bit TIFF made libtiff warn on stderr once per image it read."""
    bgra = np.random.default_rng(0).integers(0, 65536, size=(6, 8, 4), dtype=np.uint16)
    for k in range(2):
        assert cv2.imwrite(str(tmp_path / f"{k:06d}.tif"), bgra)
    level = cv2.utils.logging.getLogLevel()
    capfd.readouterr()
    got = [img for _, img in open_frames(tmp_path).iter_frames()]
    assert "TIFF_Warning" not in capfd.readouterr().err
    np.testing.assert_array_equal(got[1], to_rgb_uint8(bgra, "x"))
    assert cv2.utils.logging.getLogLevel() == level  # restored
    (tmp_path / "000001.tif").write_bytes(b"II*\x00 not really")
    with pytest.raises(InputError, match=r"000001\.tif: cannot decode image \(frame 1\)$"):
        list(open_frames(tmp_path).iter_frames())


def test_an_audio_file_is_said_to_hold_no_video(tmp_path):
    _ffmpeg("-f", "lavfi", "-i", "sine=frequency=440:duration=0.2", "-c:a", "aac", str(tmp_path / "a.mp4"))
    with pytest.raises(InputError, match=r"a\.mp4: the file holds no video stream, only audio$"):
        open_frames(tmp_path / "a.mp4")


@pytest.mark.parametrize("name, codec", [("c.m4v", "libx264"), ("c.ts", "libx264"), ("c.webm", "libvpx-vp9")])
def test_m4v_ts_and_webm_videos_are_read(tmp_path, name, codec):
    clip = _clip(tmp_path / name, **{"c:v": codec, "pix_fmt": "yuv420p"})
    src = open_frames(clip)
    got = [img for _, img in src.iter_frames()]
    assert len(src) == len(got) == 4 and src.size == (H, W)
    assert np.abs(got[2].astype(int) - _smooth(2)).mean() < 4.0
    np.testing.assert_allclose(np.diff(src.timestamps), 0.1, atol=1e-3)


def test_a_sixteen_bit_video_names_its_frames_without_a_look_at_the_disk(tmp_path, monkeypatch):
    """Each frame of a gray16 video is named (for the sample range's clipped count) by its file's
    name: VideoFileSource.where asks the file system nothing (the base class asked is_dir per frame)."""
    import pathlib

    frames = tmp_path / "frames"
    frames.mkdir()
    for k in range(3):
        _gray16(frames / f"{k:06d}.png", [[1000 * k, 10], [20, 30]])
    _ffmpeg("-i", str(frames / "%06d.png"), "-c:v", "ffv1", "-pix_fmt", "gray16le", str(tmp_path / "g16.mkv"))
    src = open_frames(tmp_path / "g16.mkv")
    assert src.where(2) == f"{tmp_path / 'g16.mkv'} frame 2"
    looked = []
    real = pathlib.Path.is_dir
    monkeypatch.setattr(pathlib.Path, "is_dir", lambda self, *a, **k: looked.append(self) or real(self, *a, **k))
    assert len(dict(src.iter_frames())) == 3
    assert not [p for p in looked if p.name == "g16.mkv"], looked


def test_opencv_s_log_level_is_set_once_per_stream_and_restored(tmp_path, monkeypatch):
    """Reading a folder sets OpenCV's process-wide log level once around the frame loop (it was got
    and set twice per image), keeps it at errors only meanwhile, and restores it after."""
    for k in range(4):
        cv2.imwrite(str(tmp_path / f"{k:06d}.png"), _rgb(k, 4, 5))
    src = open_frames(tmp_path)
    calls = []
    real_get, real_set = cv2.utils.logging.getLogLevel, cv2.utils.logging.setLogLevel
    monkeypatch.setattr(cv2.utils.logging, "getLogLevel", lambda: calls.append("get") or real_get())
    monkeypatch.setattr(cv2.utils.logging, "setLogLevel", lambda level: calls.append(level) or real_set(level))
    before = real_get()
    levels = [real_get() for _ in src.iter_frames()]  # inside the loop
    assert calls == ["get", min(before, cv2.utils.logging.LOG_LEVEL_ERROR), before], calls
    assert all(level <= cv2.utils.logging.LOG_LEVEL_ERROR for level in levels)
    assert real_get() == before
    # two views read in turn, each a stream: the level is restored once both are done
    left, right = open_frames(tmp_path).iter_frames(), open_frames(tmp_path).iter_frames()
    next(left), next(right)
    left.close()
    assert real_get() <= cv2.utils.logging.LOG_LEVEL_ERROR
    right.close()
    assert real_get() == before
