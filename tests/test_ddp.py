"""DistributedDataParallel with two CPU processes (gloo), run once for the module: 2 steps,
then a resume to 4 steps in which rank 1 cannot make the batch of step 4.

Checked: the ranks end with identical weights; the logged loss is the mean of the two
ranks' losses; DDP emits no grad-stride warning and applies the exact mean of the ranks'
gradients; a data fault on one rank stops both, after the state of step 3 is saved."""

from __future__ import annotations

import csv
import json
import os
import socket
import time
import warnings
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp

from test_train_data import _fake_sequence
from test_train_loop import _config

#: no clipping, so that the gradients the step applied can be compared with the ranks' own
NO_CLIP = 1e9
#: what rank 1 raises when it makes the batch of step 4 (0-based step 3) in the resumed session
FAULT = "fake-frame.png: cannot decode image (frame 7)"
#: what rank 1 alone raises while it builds its data sources, in a third session
SETUP_FAULT = "seqs/s0: no frames"
STRIDE_WARNING = "Grad strides do not match bucket view strides"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _fault_on_rank_1(rank: int) -> None:
    """Make rank 1's ClipStream fail on the batch of 0-based step 3, as a bad frame file would."""
    from tcstereo_cli.errors import InputError
    from tcstereo_cli.train.data import ClipStream

    batch_at = ClipStream.batch_at

    def faulty(self: ClipStream, step: int):  # noqa: ANN202
        if rank == 1 and step == 3:
            raise InputError(FAULT)
        return batch_at(self, step)

    ClipStream.batch_at = faulty  # type: ignore[method-assign]


def _worker(rank: int, world: int, port: int, data: str, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), LOCAL_RANK=str(rank),
                      WORLD_SIZE=str(world))
    torch.set_num_threads(1)
    from tcstereo_cli.errors import InputError
    from tcstereo_cli.train import loop
    from tcstereo_cli.train.distributed import ReportedByRankZero, shutdown_distributed

    local: list[float] = []  # this rank's own loss of each step
    grads: list[dict[str, torch.Tensor]] = []  # the gradients the first step applied
    step_fn = loop.train_step

    def spy(net, *args, **kwargs):  # noqa: ANN001, ANN202
        parts = step_fn(net, *args, **kwargs)
        local.append(parts["total"])
        if not grads:
            grads.append({n: p.grad.clone() for n, p in net.module.named_parameters() if p.grad is not None})
        return parts

    loop.train_step = spy
    records: list[float] = []
    run = Path(out) / "run"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = loop.train(_config(Path(data), steps=2, grad_clip=NO_CLIP), run, device="cpu", quiet=True,
                            on_step=lambda step, record: records.append(record["loss"]))
    _fault_on_rank_1(rank)
    try:
        loop.train(_config(Path(data), steps=4, grad_clip=NO_CLIP), run, resume=True, device="cpu", quiet=True)
        error = None
    except (InputError, ReportedByRankZero) as err:
        error = f"{type(err).__name__}: {err}"
    except Exception as err:  # noqa: BLE001 - e.g. gloo's, when the other rank gave up: recorded, so it fails below
        error = f"{type(err).__name__}: {err}"
    # a setup check that fails on rank 1 alone (its data, say): both ranks stop, rank 0 with its line
    build = loop.build_sources

    def rank_1_only(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        if rank == 1:
            raise InputError(SETUP_FAULT)
        return build(*args, **kwargs)

    loop.build_sources = rank_1_only
    try:
        loop.train(_config(Path(data), steps=2), Path(out) / "other", device="cpu", quiet=True)
        setup_error = None
    except (InputError, ReportedByRankZero) as err:
        setup_error = f"{type(err).__name__}: {err}"
    except Exception as err:  # noqa: BLE001 - as above
        setup_error = f"{type(err).__name__}: {err}"
    torch.save({k: v.detach().clone() for k, v in result.model.state_dict().items()}, Path(out) / f"rank{rank}.pt")
    if rank == 0:
        torch.save(grads[0], Path(out) / "grads0.pt")
    report = {"local": local, "records": records, "warnings": [str(w.message) for w in caught], "error": error,
              "setup_error": setup_error}
    (Path(out) / f"rank{rank}.json").write_text(json.dumps(report))
    shutdown_distributed()


def _spawn(out: Path, data: Path, timeout_s: float = 240.0) -> None:
    """Run :func:`_worker` on two ranks; fail (and end them) if they take longer than ``timeout_s``
    (a rank left waiting in a collective for one that gave up would hang for gloo's 30 minutes)."""
    context = mp.spawn(_worker, args=(2, _free_port(), str(data), str(out)), nprocs=2, join=False)
    deadline = time.monotonic() + timeout_s
    while not context.join(timeout=1.0):
        if time.monotonic() > deadline:
            for process in context.processes:
                process.kill()
            pytest.fail(f"the two DDP ranks did not finish within {timeout_s:.0f} s")


@pytest.fixture(scope="module")
def ddp_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ddp")
    _fake_sequence(out / "seq", 4)
    _spawn(out, out / "seq")
    return out


def _report(out: Path, rank: int) -> dict:
    return json.loads((out / f"rank{rank}.json").read_text())


def test_two_gloo_ranks_stay_in_sync(ddp_run: Path) -> None:
    r0 = torch.load(ddp_run / "rank0.pt", weights_only=True)
    r1 = torch.load(ddp_run / "rank1.pt", weights_only=True)
    assert r0.keys() == r1.keys()
    assert all(torch.equal(r0[k], r1[k]) for k in r0)
    # the ranks saw different clips (the stream depends on the rank), so agreement is DDP's doing
    from tcstereo_cli.train.augment import AugmentConfig
    from tcstereo_cli.train.data import ClipStream, SequenceFolderSource

    src = SequenceFolderSource(ddp_run / "seq", 2, AugmentConfig(crop=(32, 64)))
    b0 = ClipStream([src], [1.0], 1, seed=3, rank=0).batch_at(0)
    b1 = ClipStream([src], [1.0], 1, seed=3, rank=1).batch_at(0)
    assert not torch.equal(b0["left"], b1["left"])
    assert (ddp_run / "run" / "model_fp16.pt").is_file()  # written once, by rank 0


def test_the_logged_loss_is_the_mean_over_the_ranks(ddp_run: Path) -> None:
    local0, local1 = _report(ddp_run, 0)["local"], _report(ddp_run, 1)["local"]
    assert len(local0) == len(local1) == 3  # steps 1, 2, then step 3 of the resumed session
    assert all(a != b for a, b in zip(local0, local1))  # different clips: one rank's loss is not the batch's
    mean = [(a + b) / 2 for a, b in zip(local0, local1)]
    with open(ddp_run / "run" / "train.csv", newline="") as f:
        assert [float(r["loss"]) for r in csv.DictReader(f)] == pytest.approx(mean, rel=1e-12)
    logged = [json.loads(line) for line in (ddp_run / "run" / "log.jsonl").read_text().splitlines()]
    assert [r["loss"] for r in logged if r["kind"] == "train"] == pytest.approx(mean, rel=1e-12)
    # every rank's on_step record (whose numbers the progress bar shows) carries the same mean
    assert _report(ddp_run, 0)["records"] == _report(ddp_run, 1)["records"] == pytest.approx(mean[:2], rel=1e-12)


def test_ddp_emits_no_grad_stride_warning(ddp_run: Path) -> None:
    for rank in (0, 1):
        assert not [w for w in _report(ddp_run, rank)["warnings"] if STRIDE_WARNING in w]


def test_the_ddp_step_applies_the_mean_of_the_ranks_gradients(ddp_run: Path) -> None:
    """Each rank's gradient of step 1, computed alone from the same initial weights, averaged:
    what the DDP step applied (the model's memory format once changed after DDP was built
    and permuted the reduced gradients of the 4-D weights)."""
    from tcstereo_cli.model.tcstereo import TCStereo
    from tcstereo_cli.train.data import ClipStream, build_sources, parse_data_spec
    from tcstereo_cli.train.loop import train_step, training_predictor
    from tcstereo_cli.train.losses import LossConfig

    cfg = _config(ddp_run / "seq", steps=2, grad_clip=NO_CLIP)
    own = []
    for rank in (0, 1):
        torch.manual_seed(cfg.seed)
        model = TCStereo(cfg.model_config_object()).train()
        predictor = training_predictor(model, cfg.iters, cfg.precision, "cpu")
        sources = build_sources(parse_data_spec(cfg.data), cfg.frames, cfg.crop)
        batch = ClipStream(sources, [1.0], cfg.batch, cfg.seed, rank).batch_at(0)
        optimizer = torch.optim.AdamW(model.parameters(), lr=0.0)
        train_step(model, predictor, batch, optimizer, torch.amp.GradScaler("cpu", enabled=False), LossConfig(),
                   NO_CLIP)
        own.append({n: p.grad for n, p in model.named_parameters() if p.grad is not None})
    applied = torch.load(ddp_run / "grads0.pt", weights_only=True)
    assert applied.keys() == own[0].keys()
    scale = max(float(g.abs().max()) for g in own[0].values())
    for name, grad in applied.items():
        torch.testing.assert_close(grad, (own[0][name] + own[1][name]) / 2, rtol=0, atol=1e-6 * scale,
                                   msg=lambda m, name=name: f"{name}: {m}")


def test_a_bad_frame_on_one_rank_stops_every_rank_after_saving_the_state(ddp_run: Path) -> None:
    state = ddp_run / "run" / "checkpoints" / "last.pt"
    expected = (f"{FAULT} (making the batch of step 4); the training state of step 3 is saved in {state}: "
                "fix the data, then continue with --resume")
    # rank 0 reports it; rank 1 stops with the same line, which its command line does not repeat
    assert _report(ddp_run, 0)["error"] == f"InputError: {expected}"
    assert _report(ddp_run, 1)["error"] == f"ReportedByRankZero: {expected}"
    assert torch.load(state, weights_only=True)["step"] == 3


def test_a_setup_error_on_one_rank_stops_every_rank(ddp_run: Path) -> None:
    """Rank 1 alone failing a check before training left rank 0 waiting in DDP's first
    collective; now every rank stops, and rank 0 reports rank 1's line."""
    assert _report(ddp_run, 0)["setup_error"] == f"InputError: {SETUP_FAULT}"
    assert _report(ddp_run, 1)["setup_error"] == f"ReportedByRankZero: {SETUP_FAULT}"
    assert not (ddp_run / "other" / "checkpoints" / "last.pt").exists()
