"""DistributedDataParallel: two CPU processes (gloo) train 2 steps and end with identical weights."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import torch
import torch.multiprocessing as mp

from test_train_data import _fake_sequence
from test_train_loop import _config


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _worker(rank: int, world: int, port: int, data: str, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), LOCAL_RANK=str(rank),
                      WORLD_SIZE=str(world))
    torch.set_num_threads(1)
    from tcstereo_cli.train.distributed import shutdown_distributed
    from tcstereo_cli.train.loop import train

    result = train(_config(Path(data), steps=2), Path(out) / "run", device="cpu", quiet=True)
    torch.save({k: v.detach().clone() for k, v in result.model.state_dict().items()}, Path(out) / f"rank{rank}.pt")
    shutdown_distributed()


def test_two_gloo_ranks_stay_in_sync(tmp_path: Path) -> None:
    _fake_sequence(tmp_path / "seq", 4)
    mp.spawn(_worker, args=(2, _free_port(), str(tmp_path / "seq"), str(tmp_path)), nprocs=2, join=True)
    r0 = torch.load(tmp_path / "rank0.pt", weights_only=True)
    r1 = torch.load(tmp_path / "rank1.pt", weights_only=True)
    assert r0.keys() == r1.keys()
    assert all(torch.equal(r0[k], r1[k]) for k in r0)
    # the ranks saw different clips (the stream depends on the rank), so agreement is DDP's doing
    from tcstereo_cli.train.augment import AugmentConfig
    from tcstereo_cli.train.data import ClipStream, SequenceFolderSource

    src = SequenceFolderSource(tmp_path / "seq", 2, AugmentConfig(crop=(32, 64)))
    b0 = ClipStream([src], [1.0], 1, seed=3, rank=0).batch_at(0)
    b1 = ClipStream([src], [1.0], 1, seed=3, rank=1).batch_at(0)
    assert not torch.equal(b0["left"], b1["left"])
    assert (tmp_path / "run" / "model_fp16.pt").is_file()  # written once, by rank 0
