"""Generate a synthetic stereo sequence and write it in the project's sequence layout.

Layout written by :func:`write_sequence` (see ``docs/architecture.md``)::

    SEQ/left/000000.png right/000000.png      RGB uint8 (after sensor effects)
        disp/000000.png (KITTI uint16) disp/000000.npy (float32 pixels)
        depth/000000.npy                      float32 metres
        occ/ oov/ dynamic/ 000000.png         uint8 masks, 255 = set
        flow/000000.npy flow_valid/000000.png flow to the next frame (none for the last frame)
        calib.json poses_tum.txt poses_kitti.txt left.mp4 right.mp4

Everything is a function of the :class:`SequenceConfig`: the same config gives
the same bytes (on the same device type). The sequence is written into a hidden
folder beside ``SEQ`` (``.SEQ.tmp-XXXXXXXX``, locked while it is written) and moved
onto ``SEQ`` when complete, so ``SEQ`` is never a part of one; such a folder that a
run killed outright left is removed by the next run into ``SEQ``.
"""

from __future__ import annotations

import math
import os
import secrets
import shutil
import stat
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from tcstereo_cli.errors import OutputError
from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.io.atomic import cannot_write, is_temporary
from tcstereo_cli.run_folder import FolderLock
from tcstereo_cli.synth.effects import ViewEffects, apply_effects, sample_effects
from tcstereo_cli.synth.presets import Preset, get_preset
from tcstereo_cli.synth.scene import SceneBatch, SceneSpec, sample_scene
from tcstereo_cli.synth.stereo import render_stereo, scene_flow
from tcstereo_cli.synth.textures import texture_bank
from tcstereo_cli.synth.trajectory import sample_trajectory
from tcstereo_cli.wording import inflect

__all__ = ["SequenceConfig", "SequenceFrame", "SyntheticSequence", "check_render_device", "focal_from_fov", "holds_files",
           "write_sequence"]


def focal_from_fov(width: int, hfov_deg: float) -> float:
    """Focal length in pixels of an image ``width`` pixels wide with horizontal field of view ``hfov_deg``."""
    if not 1.0 <= hfov_deg <= 170.0:
        raise ValueError(f"horizontal field of view must be in [1, 170] degrees, got {hfov_deg}")
    return (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)


@dataclass(frozen=True)
class SequenceConfig:
    """What to generate.

    Attributes:
        frames: number of frames (>= 1). width, height: pixels.
        seed: random seed of the whole sequence.
        preset: ``easy`` or ``hard``.
        baseline_m: stereo baseline, metres. hfov_deg: horizontal field of view, degrees.
        dynamic: independently moving objects (``None``: the preset's choice).
        fps: frame rate (timestamps ``i / fps``).
        device: torch device of the renderer.
        antialias: edge-adaptive supersampling.
        texture_ids: restrict the texture bank (tests); ``None`` = all.
    """

    frames: int = 60
    width: int = 640
    height: int = 480
    seed: int = 0
    preset: str = "easy"
    baseline_m: float = 0.2
    hfov_deg: float = 70.0
    dynamic: bool | None = None
    fps: float = 10.0
    device: str = "cpu"
    antialias: bool = True
    texture_ids: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if self.frames < 1:
            raise ValueError(f"frames must be >= 1, got {self.frames}")
        if self.width < 8 or self.height < 8:
            raise ValueError(f"image size must be at least 8x8, got {self.width}x{self.height}")
        if not self.baseline_m > 0:
            raise ValueError(f"baseline must be positive (metres), got {self.baseline_m}")
        if self.fps <= 0:
            raise ValueError(f"fps must be positive, got {self.fps}")
        get_preset(self.preset)
        focal_from_fov(self.width, self.hfov_deg)
        check_render_device(self.device)


def check_render_device(device: str) -> None:
    """Refuse a renderer ``device`` torch cannot parse, or CUDA where none is.

    Raises:
        ValueError: ``"unknown torch device 'gpu'"``, ``"CUDA is not available on this machine"``.
    """
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, ValueError, TypeError):
        raise ValueError(f"unknown torch device {device!r}") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("CUDA is not available on this machine")


@dataclass
class SequenceFrame:
    """One frame's outputs, numpy, ``H x W``.

    Attributes:
        index: frame index. left, right: ``[H, W, 3]`` uint8 RGB (after effects).
        left_linear, right_linear: ``[H, W, 3]`` float32 colour before effects and quantisation.
        disp, depth, right_disp: ``[H, W]`` float32. occ, oov, dynamic: ``[H, W]`` bool.
        obj, right_obj: ``[H, W]`` int64 surface owner. flow: ``[H, W, 2]`` float32 or ``None``
        (last frame). flow_valid: ``[H, W]`` bool or ``None``.
    """

    index: int
    left: np.ndarray
    right: np.ndarray
    left_linear: np.ndarray
    right_linear: np.ndarray
    disp: np.ndarray
    depth: np.ndarray
    right_disp: np.ndarray
    occ: np.ndarray
    oov: np.ndarray
    dynamic: np.ndarray
    obj: np.ndarray
    right_obj: np.ndarray
    flow: np.ndarray | None
    flow_valid: np.ndarray | None


class SyntheticSequence:
    """A sampled sequence: path, scene, calibration, effects; frames rendered on demand.

    Attributes:
        config: the :class:`SequenceConfig`.
        preset: the resolved :class:`Preset` (with ``dynamic`` applied).
        calibration: :class:`StereoCalibration` of the rig.
        T_world_cam: ``[F, 4, 4]`` float64 left-camera poses. timestamps: ``[F]`` seconds.
        scene: the :class:`SceneSpec`. effects: ``(left, right)`` :class:`ViewEffects`.
    """

    def __init__(self, config: SequenceConfig) -> None:
        self.config = config
        self.preset: Preset = get_preset(config.preset).with_dynamic(config.dynamic)
        self.bank = texture_bank(config.device)
        rng = np.random.default_rng(np.random.SeedSequence([config.seed, 0x5EC]))
        self.T_world_cam = sample_trajectory(rng, config.frames, config.fps, self.preset.motion)
        self.timestamps = np.arange(config.frames, dtype=np.float64) / config.fps
        fx = focal_from_fov(config.width, config.hfov_deg)
        self.calibration = StereoCalibration(
            fx=fx, fy=fx, cx=(config.width - 1) / 2.0, cy=(config.height - 1) / 2.0, baseline_m=float(config.baseline_m)
        )
        ids = None if config.texture_ids is None else np.asarray(config.texture_ids)
        self.scene: SceneSpec = sample_scene(
            rng, self.T_world_cam, config.baseline_m, config.hfov_deg, self.preset, self.bank, texture_ids=ids
        )
        self.effects: tuple[ViewEffects, ViewEffects] = sample_effects(rng, self.preset.effects)

    def __len__(self) -> int:
        return self.config.frames

    def frames(self, chunk: int = 4) -> Iterator[SequenceFrame]:
        """Render every frame in order, ``chunk`` frames per renderer batch."""
        cfg = self.config
        dev = torch.device(cfg.device)
        n = cfg.frames
        K1 = torch.as_tensor(self.calibration.K, dtype=torch.float64, device=dev)
        for start in range(0, n, chunk):
            idx = list(range(start, min(n, start + chunk)))
            b = len(idx)
            scene = SceneBatch.stack([self.scene] * b, dev)
            T = torch.as_tensor(self.T_world_cam[idx], device=dev)
            K = K1.expand(b, 3, 3).contiguous()
            t = torch.as_tensor(self.timestamps[idx], device=dev)
            base = torch.full((b,), self.calibration.baseline_m, dtype=torch.float64, device=dev)
            fr = render_stereo(scene, T, K, base, t, cfg.height, cfg.width, self.bank, antialias=cfg.antialias)
            nxt = [min(i + 1, n - 1) for i in idx]
            flow, fvalid = scene_flow(
                scene, fr.hits, t, torch.as_tensor(self.timestamps[nxt], device=dev),
                torch.as_tensor(self.T_world_cam[nxt], device=dev), K, cfg.height, cfg.width,
            )
            views = []
            for view, rgb in enumerate((fr.left, fr.right)):
                out = []
                for k, i in enumerate(idx):
                    gen = torch.Generator().manual_seed(int(np.random.SeedSequence([cfg.seed, i, view]).generate_state(1)[0]))
                    out.append(apply_effects(rgb[k : k + 1], self.effects[view], gen))
                views.append(torch.cat(out, 0))

            def np_(x: torch.Tensor) -> np.ndarray:
                return x.detach().cpu().numpy()

            for k, i in enumerate(idx):
                last = i == n - 1
                yield SequenceFrame(
                    index=i,
                    left=np_(views[0][k].round().clamp(0, 255).to(torch.uint8).permute(1, 2, 0)).copy(),
                    right=np_(views[1][k].round().clamp(0, 255).to(torch.uint8).permute(1, 2, 0)).copy(),
                    left_linear=np_(fr.left[k].permute(1, 2, 0)).copy(),
                    right_linear=np_(fr.right[k].permute(1, 2, 0)).copy(),
                    disp=np_(fr.disp[k]).astype(np.float32),
                    depth=np_(fr.depth[k]).astype(np.float32),
                    right_disp=np_(fr.right_disp[k]).astype(np.float32),
                    occ=np_(fr.occ[k]), oov=np_(fr.oov[k]), dynamic=np_(fr.dynamic[k]),
                    obj=np_(fr.obj[k]), right_obj=np_(fr.right_obj[k]),
                    flow=None if last else np_(flow[k]).astype(np.float32),
                    flow_valid=None if last else np_(fvalid[k]),
                )


def _mask_png(mask: np.ndarray) -> np.ndarray:
    return np.where(mask, 255, 0).astype(np.uint8)


def holds_files(folder: str | Path) -> bool:
    """Whether ``folder`` (an existing folder) holds anything but the hidden temporaries of
    writes that were killed (:func:`tcstereo_cli.io.atomic.is_temporary`), which may be deleted."""
    return any(not is_temporary(p.name) for p in Path(folder).iterdir())


def _current_folder() -> Path | None:
    """The current folder, resolved (``None`` when it was deleted): a shell in it would see
    nothing of a sequence renamed onto it."""
    try:
        return Path.cwd().resolve()
    except OSError:
        return None


def _stages(target: Path) -> list[Path]:
    """The hidden staging folders (``.NAME.tmp-XXXXXXXX``, :func:`_staged_folder`) of the sequence
    folder ``target`` beside it and in it, sorted: a live run's, or those runs killed outright left."""
    prefix = f".{target.name}.tmp-"
    found: list[Path] = []
    for home in [target.parent, *([target] if target.is_dir() else [])]:
        try:
            found += [p for p in home.iterdir() if p.name.startswith(prefix) and is_temporary(p.name)
                      and p.is_dir() and not p.is_symlink()]
        except OSError:  # not there yet, or not to be listed (a parent writable only): nothing to take back
            pass
    return sorted(found)


def _remove_stale_stages(target: Path, out: Path, warn: Callable[[str], None] | None) -> None:
    """Remove the staging folders of ``target`` (:func:`_stages`) that runs killed outright (SIGKILL,
    the OOM killer, a power cut) left: a live run holds its own folder's
    :class:`~tcstereo_cli.run_folder.FolderLock` (:func:`_lock_stage`), which the kernel dropped when
    a run was killed, so each whose lock this process takes is certainly stale, and goes while it is
    held; one another run holds stays. Where the file system takes no locks none can be told stale:
    they stay, and ``warn`` says so in one line (``out``, as the user named it)."""
    unknown: list[Path] = []
    for stage in _stages(target):
        try:
            lock = FolderLock(stage, option="OUT", command="tcstereo synth")
        except OutputError:  # a live run's (or one that cannot be opened)
            continue
        with lock:
            if lock.fd is None:
                unknown.append(stage)
            else:
                shutil.rmtree(stage, ignore_errors=True)
    if unknown and warn is not None:
        n = len(unknown)
        warn(f"{', '.join(map(str, unknown))}: hidden {inflect(n, 'folder')} of {out} that a killed tcstereo synth may "
             f"have left; this file system takes no locks, so whether a synth still writes {inflect(n, 'it', 'them')} "
             f"cannot be told: left as {inflect(n, 'it is', 'they are')} (delete {inflect(n, 'it', 'them')} once no "
             f"synth writes {out})")


def _lock_stage(stage: Path, out: Path) -> FolderLock:
    """The :class:`~tcstereo_cli.run_folder.FolderLock` of the staging folder ``stage`` this run
    just made, held while it writes there, so that another run into ``out`` does not take the folder
    for a killed run's (:func:`_remove_stale_stages`). Another run that took it so in the instant
    before the lock (and removes it) makes this one stop.

    Raises:
        OutputError: ``OUT is being written by another tcstereo synth; ...``.
    """
    in_use = OutputError(f"{out} is being written by another tcstereo synth; wait for it to finish, or choose "
                         "another OUT")
    try:
        lock = FolderLock(stage, option="OUT", command="tcstereo synth")
    except OutputError:
        raise in_use from None
    try:
        found = os.stat(stage)
    except OSError:
        found = None
    if found is None or (found.st_dev, found.st_ino) != lock.identity:  # removed before it was locked
        lock.close()
        raise in_use
    return lock


@contextmanager
def _staged_folder(out: Path, warn: Callable[[str], None] | None = None) -> Iterator[Path]:
    """A hidden temporary folder beside ``out`` (``.NAME.tmp-XXXXXXXX``, on its file system) to
    write a sequence into: moved onto ``out`` when the block ends, deleted when it raises (Ctrl-C,
    SIGTERM, a fault), so ``out`` is a whole sequence or as it was. A SIGKILL leaves the hidden
    folder, which blocks nothing: the next run into ``out`` removes it (:func:`_remove_stale_stages`;
    ``warn`` says in one line what it cannot tell stale, where the file system takes no locks).

    ``out`` may exist empty, and is then replaced (keeping its permissions); where a rename
    cannot replace it (a mount point, the current folder, a parent this process cannot write,
    the temporaries of killed writes in it) the hidden folder is made inside it and its entries
    are moved up at the end. Faults name ``out``, not the hidden folder.

    Raises:
        OutputError: ``out`` is a file, or a folder holding files; a folder cannot be made or moved;
            another run into ``out`` took this one's hidden folder as it was made (:func:`_lock_stage`).
    """
    target = Path(os.path.realpath(out))  # a link to a folder: the sequence goes where it points
    exists = target.is_dir()
    if target.exists() and not exists:
        raise OutputError(f"cannot write {out}: it is a file, not a folder")
    if exists and holds_files(target):
        raise OutputError(f"cannot write {out}: the folder is not empty; a sequence needs a new or empty folder")
    _remove_stale_stages(target, out, warn)
    inside = exists and (os.path.ismount(target) or target == _current_folder()
                         or not os.access(target.parent, os.W_OK) or any(target.iterdir()))
    home = target if inside else target.parent
    stage = home / f".{target.name}.tmp-{secrets.token_hex(4)}"
    try:
        home.mkdir(parents=True, exist_ok=True)
        stage.mkdir()
        if exists and not inside:
            os.chmod(stage, stat.S_IMODE(target.stat().st_mode))
    except OSError as err:
        raise cannot_write(out, err) from None
    lock = _lock_stage(stage, out)  # held until the sequence is moved onto out, or the folder deleted
    moved: list[Path] = []  # entries already moved up into out (the inside case)
    try:
        yield stage
        if inside:
            for entry in sorted(stage.iterdir()):
                os.replace(entry, target / entry.name)
                moved.append(target / entry.name)
            stage.rmdir()
        else:
            os.replace(stage, target)  # a rename; onto an empty folder, too
    except BaseException as err:
        shutil.rmtree(stage, ignore_errors=True)  # the video writers have waited for their ffmpeg
        for entry in moved:  # out is left as it was, not half a sequence
            shutil.rmtree(entry, ignore_errors=True) if entry.is_dir() else entry.unlink(missing_ok=True)
        if isinstance(err, OutputError):
            raise OutputError(str(err).replace(str(stage), str(out))) from None
        if isinstance(err, OSError):
            raise cannot_write(out, err) from None
        raise
    finally:
        lock.close()


def write_sequence(
    out_dir: str | Path,
    config: SequenceConfig,
    video: bool = True,
    save_depth: bool = True,
    save_flow: bool = True,
    progress: Callable[[int, int], None] | None = None,
    warn: Callable[[str], None] | None = None,
) -> SyntheticSequence:
    """Render ``config`` and write the sequence layout under ``out_dir``: into a hidden folder
    beside it, moved onto ``out_dir`` once complete and deleted on an error or an interruption
    (:func:`_staged_folder`), so ``out_dir`` holds a whole sequence or nothing new; the hidden
    folders of ``out_dir`` that runs killed outright left are removed first.

    Args:
        out_dir: target folder: new (created), or empty.
        config: what to render.
        video: also write ``left.mp4`` and ``right.mp4`` (at the frames' size, odd ones too).
        save_depth: write ``depth/*.npy`` (``False`` only to save space, e.g. for shipped samples).
        save_flow: write ``flow/*.npy`` (``flow_valid/`` is always written).
        progress: called as ``progress(frames_done, frames_total)``.
        warn: called with what the user should know: a disparity beyond what ``disp/*.png`` holds,
            a hidden folder of ``out_dir`` that a killed run may have left but no lock tells stale.
    Returns:
        the :class:`SyntheticSequence` (calibration, poses, scene).
    Raises:
        OutputError: ``out_dir`` is a file or a folder holding files, or a file cannot be written.
    """
    from tcstereo_cli.io.disparity import kitti_png_clip_warning

    out = Path(out_dir)
    with _staged_folder(out, warn) as stage:
        seq, peak, peak_frame = _write_into(stage, config, video, save_depth, save_flow, progress)
    clipped = kitti_png_clip_warning(peak, peak_frame, out / "disp")
    if clipped is not None and warn is not None:
        warn(clipped)
    return seq


def _write_into(
    out: Path, config: SequenceConfig, video: bool, save_depth: bool, save_flow: bool,
    progress: Callable[[int, int], None] | None,
) -> tuple[SyntheticSequence, float, int]:
    """Write the sequence into the folder ``out``; returns it with its largest disparity and the
    frame of that."""
    from tcstereo_cli.io.calib import write_calibration_json
    from tcstereo_cli.io.disparity import write_disparity, write_npy, write_png
    from tcstereo_cli.io.poses import Trajectory, write_pose_files
    from tcstereo_cli.io.video import VideoWriter

    seq = SyntheticSequence(config)
    writers = []
    peak, peak_frame = 0.0, -1  # the largest disparity, for the PNGs' range
    if video:
        # at the frames' size: padded to an even one, the videos would not match the ground truth
        writers = [VideoWriter(out / f"{view}.mp4", fps=config.fps, exact_size=True) for view in ("left", "right")]
    try:
        for fr in seq.frames():
            name = f"{fr.index:06d}"
            write_png(out / "left" / f"{name}.png", fr.left)
            write_png(out / "right" / f"{name}.png", fr.right)
            write_disparity(out / "disp" / name, fr.disp, formats=("png", "npy"))
            if (top := float(np.max(fr.disp, initial=0.0))) > peak:
                peak, peak_frame = top, fr.index
            if save_depth:
                write_npy(out / "depth" / f"{name}.npy", fr.depth)
            write_png(out / "occ" / f"{name}.png", _mask_png(fr.occ))
            write_png(out / "oov" / f"{name}.png", _mask_png(fr.oov))
            write_png(out / "dynamic" / f"{name}.png", _mask_png(fr.dynamic))
            if fr.flow is not None and fr.flow_valid is not None:
                if save_flow:
                    write_npy(out / "flow" / f"{name}.npy", fr.flow)
                write_png(out / "flow_valid" / f"{name}.png", _mask_png(fr.flow_valid))
            for w, img in zip(writers, (fr.left, fr.right)):
                w.write(img)
            if progress is not None:
                progress(fr.index + 1, config.frames)
        for w in writers:
            w.close()
    except BaseException:
        for w in writers:
            w.__exit__(RuntimeError, RuntimeError("aborted"), None)
        raise
    write_calibration_json(out / "calib.json", seq.calibration)
    traj = Trajectory(seq.T_world_cam, seq.timestamps)
    write_pose_files(out / "poses_tum.txt", out / "poses_kitti.txt", traj)
    return seq, peak, peak_frame
