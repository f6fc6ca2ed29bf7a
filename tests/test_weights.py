"""Key map, test-vector initialisation, strict reference loading and our checkpoint format."""

import hashlib
import math
import struct
import zlib

import pytest
import torch

from tcstereo_cli.errors import CheckpointError
from tcstereo_cli.model.registry import get_config
from tcstereo_cli.model.tcstereo import TCStereo
from tcstereo_cli.model.weights import (
    load_checkpoint,
    load_official_state_dict,
    load_weights,
    official_to_ours,
    ours_to_official,
    save_checkpoint,
    state_dict_sha256,
)


@pytest.fixture(scope="module")
def official_keys():
    from conftest import compat_file

    path = compat_file("official_keys.txt")
    keys = {}
    for line in path.read_text().splitlines():
        if line.strip():
            name, shape = line.split(" [")
            keys[name] = [int(s) for s in shape.rstrip("]").split(",")]
    return keys


@pytest.fixture(scope="module")
def model():
    return TCStereo()


@pytest.fixture(scope="module")
def official_sd(official_keys, official_state):
    """A reference-named state_dict built from our init (what a real .pth holds)."""
    return {ours_to_official(k): v for k, v in official_state.items()}


def test_key_map_is_a_bijection_onto_the_official_names(official_keys, model):
    ours = model.state_dict()
    assert len(ours) == len(official_keys) == 250
    mapped = {ours_to_official(k): list(v.shape) for k, v in ours.items()}
    assert mapped == official_keys
    assert all(official_to_ours(ours_to_official(k)) == k for k in ours)
    assert sum(v.numel() for v in ours.values()) == 16_735_005
    assert official_to_ours("cnet.outputs08.0.1.weight") == "context_encoder.heads0.0.1.weight"
    assert official_to_ours("previous_current_hideen_fuse.2.convq.bias") == "state_fusion.2.convq.bias"


def test_init_rule_by_hand(official_sd):
    sd = {official_to_ours(k): v for k, v in official_sd.items()}
    key = "update_block.gru08.convzr.weight"
    g = torch.Generator().manual_seed(zlib.crc32(key.encode()))
    expected = torch.randn((256, 384, 3, 3), generator=g) / math.sqrt(384 * 9)
    assert torch.equal(sd[official_to_ours(key)], expected)
    key = "update_block.gru08.convzr.bias"
    g = torch.Generator().manual_seed(zlib.crc32(key.encode()))
    assert torch.equal(sd[official_to_ours(key)], torch.randn((256,), generator=g) * 0.01)


@pytest.mark.parametrize("wrap", ["bare", "model", "module"])
def test_reference_checkpoint_loads_in_every_wrapping(tmp_path, official_sd, model, wrap):
    if wrap == "bare":
        obj = official_sd
    elif wrap == "model":
        obj = {"model": official_sd, "total_steps": 10}
    else:
        obj = {"model": {"module." + k: v for k, v in official_sd.items()}}
    path = tmp_path / "ref.pth"
    torch.save(obj, path)
    target = model
    for prm in target.parameters():
        torch.nn.init.zeros_(prm)
    info = load_weights(target, path)
    assert info["format"] == "official"
    key = "feature_head.proj.weight"
    assert torch.equal(target.state_dict()[key], official_sd["conv2.1.weight"])


def test_strict_errors_list_missing_unexpected_and_misshaped(official_sd, model):
    bad = dict(official_sd)
    del bad["cnet.conv1.bias"]
    bad["extra.weight"] = torch.zeros(1)
    bad["conv2.1.bias"] = torch.zeros(7)
    with pytest.raises(CheckpointError) as err:
        load_official_state_dict(model, bad, source="x.pth")
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("x.pth:")
    assert "missing 1: cnet.conv1.bias" in msg
    assert "unexpected 1: extra.weight" in msg
    assert "mis-shaped 1: feature_head.proj.bias [7]!=[256]" in msg


def test_unreadable_and_wrong_preset(tmp_path, official_sd, model):
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match=r"junk.pth: not a PyTorch checkpoint \(\.pt / \.pth\)"):
        load_weights(model, junk)
    junk.write_bytes(b"PK\x03\x04 a zip cut short")  # torch's own format, damaged
    with pytest.raises(CheckpointError, match="junk.pth: cannot read checkpoint"):
        load_weights(model, junk)
    with pytest.raises(CheckpointError, match="not found"):
        load_weights(model, tmp_path / "none.pth")
    with pytest.raises(CheckpointError, match=r"mis-shaped"):
        load_official_state_dict(TCStereo(get_config("fast")), official_sd)


@pytest.mark.parametrize("half", [False, True])
def test_own_checkpoint_round_trip(tmp_path, half):
    torch.manual_seed(0)
    model = TCStereo(get_config("fast"))
    path = tmp_path / "ours.pt"
    digest = save_checkpoint(path, model, "fast", extra={"step": 3}, half=half)
    loaded, meta = load_checkpoint(path)
    assert meta["preset"] == "fast" and meta["sha256"] == digest and meta["extra"] == {"step": 3}
    assert meta["config"] == model.config and not loaded.training
    for k, v in model.state_dict().items():
        w = loaded.state_dict()[k]
        assert w.dtype == torch.float32
        assert torch.allclose(w, v, atol=1e-3 if half else 0.0)
    # tampering is detected
    obj = torch.load(path, weights_only=True)
    obj["state_dict"]["update_block.delta_head.conv2.bias"] += 1
    torch.save(obj, path)
    with pytest.raises(CheckpointError, match="hash mismatch"):
        load_checkpoint(path)


def test_own_checkpoint_into_a_different_config_is_refused(tmp_path):
    path = tmp_path / "fast.pt"
    save_checkpoint(path, TCStereo(get_config("fast")), "fast")
    with pytest.raises(CheckpointError, match="different model config"):
        load_weights(TCStereo(get_config("raft_baseline")), path)


def test_channels_last_model_hashes_like_the_contiguous_one(tmp_path):
    torch.manual_seed(0)
    model = TCStereo(get_config("fast"))
    digest = state_dict_sha256(model.state_dict())
    model.to(memory_format=torch.channels_last)
    state = model.state_dict()
    # a 1x1 conv weight in channels_last: "contiguous" by torch, yet its last stride is not 1
    pointwise = [v for v in state.values() if v.dim() == 4 and v.shape[2:] == (1, 1) and v.shape[1] > 1]
    assert pointwise and pointwise[0].is_contiguous() and pointwise[0].stride(-1) != 1
    assert state_dict_sha256(state) == digest
    # a 0-dim tensor hashes too: name|dtype|shape| then its 4 little-endian float32 bytes
    expected = hashlib.sha256(b"s|torch.float32|[]|" + struct.pack("<f", 1.5)).hexdigest()
    assert state_dict_sha256({"s": torch.tensor(1.5)}) == expected
    path = tmp_path / "sub" / "cl.pt"
    assert save_checkpoint(path, model, "fast") == digest
    assert [p.name for p in path.parent.iterdir()] == ["cl.pt"]  # written atomically: no temporary left
    assert load_checkpoint(path)[1]["sha256"] == digest


class _NotWeights:
    """A class of the test module: torch's weights-only unpickler refuses to build it."""


def test_a_pickle_that_is_not_weights_says_so_without_torch_s_advice_or_warning(tmp_path, model):
    """torch's refusal ended the one-line error with "Re-running torch.load with weights_only set to
    False will likely succeed" (unsafe for a file of unknown origin) after its UserWarning."""
    import pickle
    import warnings

    objects = tmp_path / "objects.pt"
    torch.save({"model": _NotWeights()}, objects)
    plain = tmp_path / "plain.pkl"
    plain.write_bytes(pickle.dumps({"model": [1, 2]}, protocol=4))  # torch warns of protocol 4
    cases = {
        objects: "it holds other Python objects, which are not loaded, for safety (unpickling them can run code)",
        plain: "a pickle, but not one torch.save wrote",
    }
    for path, why in cases.items():
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with pytest.raises(CheckpointError) as err:
                load_weights(model, path)
        assert str(err.value) == f"{path}: not a weights file in tcstereo's format nor a state_dict of tensors: {why}"
        assert err.value.__cause__ is None and not caught, [str(w.message) for w in caught]
