"""The pre-rendered clip pool: shards hold what the generator renders; sampling and specs."""

from pathlib import Path

import numpy as np
import pytest
import torch

from tcstereo_cli.errors import InputError
from tcstereo_cli.synth.clips import ground_truth_valid, make_clip_batch
from tcstereo_cli.train.augment import AugmentConfig
from tcstereo_cli.train.data import TRAIN_SEED_MIN, build_sources, parse_data_spec
from tcstereo_cli.train.pool import PoolSource, render_pool, shard_seed

NO_AUG = AugmentConfig(
    brightness=0.0, contrast=0.0, saturation=(1.0, 1.0), hue=0.0, asymmetric_prob=0.0, eraser_prob=0.0
)


@pytest.fixture(scope="module")
def pool(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("pool")
    render_pool(root, shards=2, clips=2, frames=3, size=(32, 48), seed=1)
    return root


def test_shards_hold_the_generator_output(pool: Path) -> None:
    shard = torch.load(pool / "pool-0001.pt", weights_only=True)
    assert shard["meta"] == {"seed": shard_seed(1, 1), "preset": "hard", "size": [32, 48], "frames": 3}
    assert shard_seed(1, 1) >= TRAIN_SEED_MIN
    raw = make_clip_batch(2, 3, (32, 48), shard_seed(1, 1), "hard", "cpu", occlusion=False)
    assert shard["left"].dtype == torch.uint8 and shard["left"].shape == (2, 3, 3, 32, 48)
    assert torch.equal(shard["left"], raw["left"].round().clamp(0, 255).to(torch.uint8))
    assert torch.equal(shard["disp"], raw["disp"].float())
    assert torch.allclose(shard["T_world_cam"], raw["T_world_cam"].double())


def test_render_pool_keeps_existing_shards(pool: Path) -> None:
    before = (pool / "pool-0000.pt").stat().st_mtime_ns
    render_pool(pool, shards=2, clips=2, frames=3, size=(32, 48), seed=1)
    assert (pool / "pool-0000.pt").stat().st_mtime_ns == before


def test_sample_without_augmentation_returns_stored_windows(pool: Path) -> None:
    source = PoolSource(pool, frames=2, crop=(32, 48), augment=NO_AUG)
    assert len(source) == 4
    batch = source.sample(3, np.random.default_rng(0))
    assert batch["left"].shape == (3, 2, 3, 32, 48) and batch["left"].dtype == torch.float32
    assert batch["K"].shape == (3, 3, 3) and batch["baseline"].shape == (3,)
    shards = [torch.load(pool / f"pool-{k:04d}.pt", weights_only=True) for k in range(2)]
    # every sampled clip is a 2-frame window of a stored clip, frames kept in order
    for b in range(3):
        found = any(
            torch.equal(batch["left"][b], s["left"][i, t : t + 2].float())
            and torch.equal(batch["disp"][b], s["disp"][i, t : t + 2])
            for s in shards for i in range(2) for t in range(2)
        )
        assert found, f"clip {b} is not a window of the pool"


def test_ground_truth_valid_by_hand() -> None:
    disp = torch.tensor([[0.5, 0.0, -2.0], [float("nan"), float("inf"), 40.0]])
    want = torch.tensor([[True, False, False], [False, False, True]])
    assert torch.equal(ground_truth_valid(disp), want)


def test_sampled_clips_are_supervised_where_the_match_leaves_the_right_image(pool: Path, tmp_path: Path) -> None:
    """A pool written by an older version stored ``valid`` without the left-border pixels whose
    match falls outside the right image; sampling supervises every pixel with ground truth."""
    old = tmp_path / "old"
    old.mkdir()
    for k in range(2):
        shard = torch.load(pool / f"pool-{k:04d}.pt", weights_only=True)
        x = torch.arange(shard["disp"].shape[-1], dtype=torch.float32)
        outside = (x - shard["disp"] < -0.5) & (shard["disp"] > 0)
        assert outside.any(), "the test needs clips with left-border pixels whose match is outside"
        shard["valid"] = shard["valid"] & ~outside
        torch.save(shard, old / f"pool-{k:04d}.pt")
    batch = PoolSource(old, frames=3, crop=(32, 48), augment=NO_AUG).sample(4, np.random.default_rng(0))
    x = torch.arange(48, dtype=torch.float32)
    outside = (x - batch["disp"] < -0.5) & (batch["disp"] > 0)
    assert outside.any()
    assert torch.equal(batch["valid"], torch.isfinite(batch["disp"]) & (batch["disp"] > 0))
    assert bool(batch["valid"][outside].all())


def test_larger_pool_clips_are_cropped_to_the_training_size(pool: Path) -> None:
    source = PoolSource(pool, frames=2, crop=(32, 32))
    batch = source.sample(2, np.random.default_rng(1))
    assert batch["left"].shape == (2, 2, 3, 32, 32)
    assert batch["disp"].shape == (2, 2, 1, 32, 32)


def test_pool_spec_and_errors(pool: Path, tmp_path: Path) -> None:
    specs = parse_data_spec(f"pool:{pool}:2,synth")
    assert (specs[0].kind, specs[0].path, specs[0].weight) == ("pool", pool, 2.0)
    sources = build_sources(specs[:1], frames=2, crop=(32, 48))
    assert isinstance(sources[0], PoolSource)
    with pytest.raises(ValueError, match="needs a folder"):
        parse_data_spec("pool")
    with pytest.raises(InputError, match="no pool shards"):
        PoolSource(tmp_path, frames=2, crop=(32, 48))
    with pytest.raises(InputError, match=r"pool-0000\.pt: pool clips have 3 frames, 4 requested \(--frames\)$"):
        PoolSource(pool, frames=4, crop=(32, 48))
    with pytest.raises(InputError, match=rf"^{pool}: frames of 32x48 \(HxW\) are smaller than --crop 64x64 "
                                         r"\(HxW\); the largest --crop that fits them is 32x32 \(HxW\)$"):
        PoolSource(pool, frames=2, crop=(64, 64))
    # through build_sources, with the network of the run: fast refuses 32x32, so no crop fits
    with pytest.raises(InputError, match=rf"^{pool}: frames of 32x48 \(HxW\) are smaller than --crop 64x64 "
                                         r"\(HxW\); no --crop fits them: the largest within them, 32x32 \(HxW\), "
                                         r"leaves 1x1 at the coarsest level of the fast network \(1/32 of it\), "):
        build_sources(specs[:1], frames=2, crop=(64, 64), norm_factor=32, network="fast")


def test_every_shard_must_hold_the_clip_length(pool: Path, tmp_path: Path) -> None:
    """A pool whose later shard holds shorter clips is refused naming that shard, not only
    when a clip happens to draw from it."""
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    (mixed / "pool-0000.pt").write_bytes((pool / "pool-0000.pt").read_bytes())
    render_pool(tmp_path / "short", shards=1, clips=2, frames=2, size=(32, 48), seed=5)
    (mixed / "pool-0001.pt").write_bytes((tmp_path / "short" / "pool-0000.pt").read_bytes())
    assert len(PoolSource(mixed, frames=2, crop=(32, 48))) == 4
    with pytest.raises(InputError, match=r"mixed/pool-0001\.pt: pool clips have 2 frames, 3 requested"):
        PoolSource(mixed, frames=3, crop=(32, 48))
