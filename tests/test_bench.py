"""``tcstereo bench`` on tiny sequences: results.json structure and values re-derived independently."""

from __future__ import annotations

import copy
import json
import re
import shutil
import statistics
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.bench import (
    FLOP_FRAME,
    METHOD_KEYS,
    SYNTH_SEEDS,
    BenchConfig,
    BenchSequence,
    _add_efficiency,
    _median_ms,
    max_disp_for,
    plan_methods,
    prepare_sequences,
    result_notes,
    run_bench,
    summary_tables,
)
from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import CheckpointError, InputError
from tcstereo_cli.evaluation import evaluate

OCC_COLS = 5  # left columns marked occluded in the test ground truth


def _with_ground_truth(seq) -> Path:  # noqa: ANN001 - conftest's StereoSequence
    """Add disp/*.npy (the constant true disparity) and occ/*.png (the first columns) to a conftest sequence."""
    (seq.root / "disp").mkdir()
    (seq.root / "occ").mkdir()
    occ = np.zeros((seq.height, seq.width), np.uint8)
    occ[:, :OCC_COLS] = 255
    for t in range(seq.n_frames):
        np.save(seq.root / "disp" / f"{t:06d}.npy", np.full((seq.height, seq.width), seq.disparity, np.float32))
        cv2.imwrite(str(seq.root / "occ" / f"{t:06d}.png"), occ)
    return seq.root


@pytest.fixture(scope="module")
def sgbm_bench(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict]:
    """One sgbm bench run on the first 3 of 4 frames of a 64x48 sequence: (sequence root, out dir, results.json)."""
    from conftest import _write_sequence

    root = tmp_path_factory.mktemp("bench")
    seq_root = _with_ground_truth(_write_sequence(root / "plane", n_frames=4, height=48, width=64, disparity=5))
    out = root / "out"
    run_bench(BenchConfig(out_dir=out, methods=("sgbm",), synth=(), data=(seq_root,), frames=3))
    return seq_root, out, json.loads((out / "results.json").read_text())


def test_results_json_structure(sgbm_bench: tuple[Path, Path, dict]) -> None:
    _, out, doc = sgbm_bench
    assert doc["tool"] == "tcstereo bench"
    assert doc["settings"]["frames"] == 3 and doc["settings"]["warmup_frames"] == 2
    assert [s["name"] for s in doc["sequences"]] == ["plane"]
    assert doc["sequences"][0]["frames"] == 3
    assert doc["matmul"] == {}  # no network ran: no yardstick needed
    (row,) = doc["results"]
    assert (row["method"], row["sequence"], row["status"], row["reason"]) == ("sgbm", "plane", "ok", None)
    assert set(row["accuracy"]) == {"all", "noc", "occ"}
    assert set(row["accuracy"]["all"]) == {"epe", "bad1", "bad3", "d1", "n_valid"}
    assert set(row["temporal"]) == {"all", "occ"}
    assert set(row["temporal"]["all"]) == {"abs_dd", "relu_de", "n_valid"}
    assert row["compute"] is None  # OpenCV: no counted torch work
    assert row["describe"]["name"] == "sgbm" and row["describe"]["fill"] is True
    assert row["describe"]["max_disp"] == 16.0  # 1.1 x 5 px ground truth, at least 16
    assert [p["frame"] for p in row["per_pair"]] == [0, 1]
    for name in ("results.md", "plots/accuracy_vs_time.png", "plots/temporal_dd.png"):
        assert (out / name).is_file(), name


def test_accuracy_equals_evaluation_of_the_same_folder(sgbm_bench: tuple[Path, Path, dict]) -> None:
    seq_root, out, doc = sgbm_bench
    (row,) = doc["results"]
    run_dir = Path(row["run_dir"])
    assert sorted(p.name for p in (run_dir / "disp").iterdir()) == ["000000.npy", "000001.npy", "000002.npy"]
    # independent: evaluate the three written maps against the first three ground-truth maps directly
    gt = seq_root / "disp"
    preds = [np.load(run_dir / "disp" / f"{t:06d}.npy") for t in range(3)]
    occ = np.zeros((48, 64), bool)
    occ[:, :OCC_COLS] = True
    epe_all = np.mean([np.abs(p - np.load(gt / f"{t:06d}.npy")).mean() for t, p in enumerate(preds)])
    epe_occ = np.mean([np.abs(p - 5.0)[occ].mean() for p in preds])
    assert row["accuracy"]["all"]["epe"] == pytest.approx(epe_all, rel=1e-9)
    assert row["accuracy"]["occ"]["epe"] == pytest.approx(epe_occ, rel=1e-9)
    assert row["accuracy"]["all"]["n_valid"] == 3 * 48 * 64
    # and the evaluation module on the bench's ground-truth view gives the same numbers
    ev = evaluate(run_dir, gt=doc["sequences"][0]["gt"])
    assert row["accuracy"]["all"]["epe"] == ev.summary["accuracy"]["all"]["epe"]
    assert row["temporal"]["all"]["abs_dd"] == ev.summary["temporal"]["all"]["abs_dd"]
    assert row["temporal"]["occ"]["relu_de"] == ev.summary["temporal"]["occ"]["relu_de"]


def test_speed_and_memory_come_from_the_run(sgbm_bench: tuple[Path, Path, dict]) -> None:
    _, _, doc = sgbm_bench
    (row,) = doc["results"]
    run_json = json.loads((Path(row["run_dir"]) / "run.json").read_text())
    ms = [r["ms"] for r in run_json["per_frame"]]
    assert row["speed"]["ms_all"] == ms
    assert row["speed"]["ms_per_frame"] == statistics.median(ms[2:]) == ms[2]  # 3 frames, 2 warm-up
    assert row["speed"]["fps"] == pytest.approx(1000.0 / ms[2])
    assert row["speed"]["frames_timed"] == 1
    mem = row["memory"]
    assert 10 * 2**20 < mem["peak_rss_bytes"] <= mem["process_peak_rss_bytes"]
    assert mem["cuda_peak_bytes"] is None


def test_markdown_table_shows_the_values(sgbm_bench: tuple[Path, Path, dict]) -> None:
    _, out, doc = sgbm_bench
    (row,) = doc["results"]
    md = (out / "results.md").read_text()
    assert f"| OpenCV SGBM (filled) | plane | {row['accuracy']['all']['epe']:.3f} |" in md
    (title1, head1, rows1), (title2, head2, rows2) = summary_tables(doc)
    assert head1[2:4] == ["EPE", ">1px %"] and rows1[0][-1] == "ok"
    assert rows2[0][2] == f"{row['speed']['ms_per_frame']:.1f}"


def test_median_after_warmup() -> None:
    assert _median_ms([10.0, 20.0, 5.0, 7.0, 9.0]) == (7.0, 3)
    assert _median_ms([3.0, 4.0]) == (3.5, 2)  # too few frames: all of them
    assert _median_ms([]) == (None, 0)


def test_sgbm_range_without_ground_truth_scales_with_width(tmp_path: Path) -> None:
    seq = BenchSequence("x", tmp_path, tmp_path, tmp_path, 3, (1280, 720), None, None, None, "data")
    assert max_disp_for(seq, "sgbm") == 256.0
    assert max_disp_for(BenchSequence("y", tmp_path, tmp_path, tmp_path, 3, (64, 48), None, None, None, "data"),
                        "sgbm") == 16.0


def test_config_validation(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="--methods: unknown bogus"):
        BenchConfig(out_dir=tmp_path, methods=("bogus",))
    with pytest.raises(InputError, match="no sequences"):
        BenchConfig(out_dir=tmp_path, synth=())
    with pytest.raises(InputError, match="--frames"):
        BenchConfig(out_dir=tmp_path, frames=0)
    q = BenchConfig.quick_defaults(tmp_path, frames=4)
    assert (q.size, q.frames, q.quick) == ((160, 120), 4, True)
    assert SYNTH_SEEDS == {"easy": 9001, "hard": 9002}


def test_a_given_sequence_s_settings_and_missing_poses_are_said_as_bench_takes_them(
        sgbm_bench: tuple[Path, Path, dict], tmp_path: Path) -> None:
    """With --no-synth, results.md said "640x480, 20 frames per sequence" (the generator's defaults);
    a sequence folder without poses had its rows told to "pass --poses FILE", which bench does not take."""
    seq_root, out, doc = sgbm_bench
    assert doc["settings"]["size"] is None
    assert "- settings: the first 3 frames of each sequence given (or fewer), median time after 2 warm-up" in (
        out / "results.md").read_text()
    bare = tmp_path / "bare"
    shutil.copytree(seq_root, bare)
    for name in ("poses_tum.txt", "poses_kitti.txt"):
        (bare / name).unlink(missing_ok=True)
    result = run_bench(BenchConfig(out_dir=tmp_path / "out", methods=("sgbm",), synth=(), data=(bare,), frames=3))
    (row,) = result.rows
    assert f"temporal metrics skipped: they need poses (poses_tum.txt or poses_kitti.txt) in the sequence folder {bare}" \
        in row["notes"], row["notes"]


def test_missing_weights_are_refused_and_the_plan_keeps_table_order(tmp_path: Path, stereo_sequence) -> None:  # noqa: ANN001
    """A --weights file not there is refused before anything runs (it was a 'skipped' row)."""
    config = BenchConfig(out_dir=tmp_path / "out", methods=("sgbm", "tcstereo"), synth=(), data=(stereo_sequence.root,),
                         weights=tmp_path / "nope.pt", frames=2)
    specs = plan_methods(config)
    assert [s.key for s in specs] == ["tcstereo", "sgbm"]  # table order, whatever the request order
    with pytest.raises(CheckpointError) as err:
        run_bench(config)
    assert str(err.value) == f"--weights {tmp_path / 'nope.pt'}: checkpoint file not found"
    assert not (tmp_path / "out").exists()
    (row,) = run_bench(replace(config, methods=("sgbm",), weights=None)).rows
    assert row["status"] == "ok"
    assert row["accuracy"] is None  # no ground truth in this sequence
    assert any("no ground truth" in n for n in row["notes"])


def test_unreadable_checkpoint_in_the_child_is_reported_not_raised(tmp_path: Path, stereo_sequence,  # noqa: ANN001
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """A checkpoint the child cannot load (bench refuses a given one up front: that check is left
    out here, as for shipped weights that went bad) is a row saying why, not a crash."""
    import tcstereo_cli.bench as bench

    monkeypatch.setattr(bench, "check_weights", lambda config: None)
    bad = tmp_path / "garbage.pt"
    bad.write_bytes(b"not a checkpoint")
    config = BenchConfig(out_dir=tmp_path / "out", methods=("tcstereo-single",), synth=(), data=(stereo_sequence.root,),
                         weights=bad, frames=2, quick=True)
    (row,) = run_bench(config).rows
    error_type = row["reason"].split(":", 1)[0]
    assert error_type.endswith("Error"), row["reason"]  # "<exception type>: <its one line>" from the child
    assert row["status"] == ("skipped" if error_type == "CheckpointError" else "failed")
    assert row["speed"] is None and row["accuracy"] is None
    saved = json.loads((tmp_path / "out" / "results.json").read_text())["results"][0]
    assert (saved["status"], saved["reason"]) == (row["status"], row["reason"])


def test_data_folder_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="folder not found"):
        prepare_sequences(BenchConfig(out_dir=tmp_path, synth=(), data=(tmp_path / "missing",)))
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no left/ and right/"):
        prepare_sequences(BenchConfig(out_dir=tmp_path, synth=(), data=(tmp_path / "empty",)))


def test_data_folders_are_checked_before_anything_is_generated_or_written(tmp_path: Path, make_sequence) -> None:  # noqa: ANN001
    """A bad --data folder stops the bench at once: no synthetic sequence generated, no OUT made."""
    out = tmp_path / "out"

    def refused(data: Path, match: str, **kw: object) -> None:
        with pytest.raises(InputError, match=match):
            run_bench(BenchConfig(out_dir=out, methods=("sgbm",), synth=("easy",), data=(data,), **kw))
        assert not out.exists()

    refused(tmp_path / "missing", "folder not found")
    poses = make_sequence(tmp_path / "poses")
    lines = poses.poses_tum.read_text().splitlines()
    poses.poses_tum.write_text("\n".join([*lines[:3], " ".join(lines[3].split()[:7]), *lines[4:]]) + "\n")
    refused(poses.root, r"poses_tum\.txt line 4: expected 8 numbers \(TUM\), got 7")
    big = _with_ground_truth(make_sequence(tmp_path / "big"))
    np.save(big / "disp" / "000000.npy", np.ones((96, 128), np.float32))
    refused(big, r"ground truth 000000\.npy is 128x96 but the frames are 64x48")
    short = make_sequence(tmp_path / "short")
    (short.right / "000003.png").unlink()
    refused(short.root, r"has 4 frames but right .* has 3 \(--frames 3 uses the frames both have\)", frames=4)
    (seq,) = prepare_sequences(BenchConfig(out_dir=out, synth=(), data=(short.root,), frames=3))
    assert seq.frames == 3


def test_a_sequence_that_fails_evaluation_fails_its_row_not_the_bench(tmp_path: Path, make_sequence) -> None:  # noqa: ANN001
    root = _with_ground_truth(make_sequence(tmp_path / "late"))
    np.save(root / "disp" / "000002.npy", np.ones((96, 128), np.float32))  # frame 2 only: found by the evaluation
    result = run_bench(BenchConfig(out_dir=tmp_path / "out", methods=("sgbm",), synth=(), data=(root,), frames=3))
    (row,) = result.rows
    assert row["status"] == "failed" and re.match(r"evaluation: frame 2\b", row["reason"]), row["reason"]
    assert row["speed"]["ms_per_frame"] > 0  # the run itself counted
    saved = json.loads((tmp_path / "out" / "results.json").read_text())["results"][0]
    assert saved["status"] == "failed" and (tmp_path / "out" / "results.md").is_file()


def test_cli_end_to_end_and_bad_options(tmp_path: Path, stereo_sequence) -> None:  # noqa: ANN001
    runner = CliRunner()
    out = tmp_path / "out"
    res = runner.invoke(cli, ["bench", "--no-synth", "--data", str(stereo_sequence.root), "--methods", "sgbm",
                              "--frames", "2", "-q", "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert "OpenCV SGBM (filled)" in res.output and "results.json" in res.output
    assert json.loads((out / "results.json").read_text())["results"][0]["status"] == "ok"
    res = runner.invoke(cli, ["bench", "--methods", "sgbm,foo", "-o", str(out)])
    assert res.exit_code == 2 and "foo" in res.output
    res = runner.invoke(cli, ["bench", "--size", "640by480", "-o", str(out)])
    assert res.exit_code == 2 and "WIDTHxHEIGHT" in res.output
    res = runner.invoke(cli, ["bench", "--no-synth", "-o", str(out)])
    assert res.exit_code == 2 and "--no-synth leaves no sequences" in res.output
    assert set(METHOD_KEYS) <= set(runner.invoke(cli, ["bench", "--help"]).output.replace(",", " ").split())


#: a narrow network so the test stays small (the official architecture: fewer channels, 1 GRU level, 1/8 resolution)
TINY = {"hidden_dims": (16,), "n_gru_layers": 1, "encoder_dims": (8, 8, 16), "feature_dim": 16, "motion_dim": 16,
        "grad_context_dim": 8, "completion_dim": 8, "n_downsample": 3, "corr_levels": 2}


def test_network_flops_and_efficiency_are_consistent(tmp_path: Path, make_sequence) -> None:  # noqa: ANN001
    import torch

    from tcstereo_cli.io.calib import read_calibration
    from tcstereo_cli.io.frames import open_frames
    from tcstereo_cli.io.poses import read_poses
    from tcstereo_cli.methods.registry import create_method
    from tcstereo_cli.model.config import ModelConfig
    from tcstereo_cli.model.tcstereo import TCStereo
    from tcstereo_cli.model.weights import save_checkpoint
    from tcstereo_cli.perf import count_flops

    seq = make_sequence(tmp_path / "seq", n_frames=2, height=48, width=64)
    torch.manual_seed(0)
    ckpt = tmp_path / "tiny.pt"
    save_checkpoint(ckpt, TCStereo(ModelConfig(**TINY)), "tiny")
    config = BenchConfig(out_dir=tmp_path / "out", methods=("tcstereo",), synth=(), data=(seq.root,), weights=ckpt,
                         frames=2, quick=True, device="cpu", precision="fp32")
    result = run_bench(config)
    (row,) = result.rows
    assert row["status"] == "ok", row["reason"]
    assert row["describe"]["precision"] == "fp32" and row["describe"]["single_frame"] is False
    comp = row["compute"]
    assert comp["precision"] == "fp32" and comp["rate_dtype"] == "fp32" and comp["flop_frame"] == FLOP_FRAME
    assert comp["rate_flop_per_s"] == result.matmul["fp32"]["flop_per_s"]
    assert set(result.matmul) == {"fp32", "bf16"}
    s = row["speed"]["ms_per_frame"] / 1000.0
    assert row["speed"]["ms_per_frame"] == statistics.median(row["speed"]["ms_all"])  # 2 frames: no warm-up left out
    assert comp["achieved_flop_per_s"] == pytest.approx(comp["flop_per_frame"] / s)
    assert comp["efficiency"] == pytest.approx(comp["flop_per_frame"] / s / comp["rate_flop_per_s"])
    assert sum(comp["by_operator"].values()) == comp["flop_per_frame"]
    # independent count: the same method stepped here, frame FLOP_FRAME counted
    method = create_method("tcstereo", weights=ckpt, device="cpu", precision="fp32")
    calib, traj = read_calibration(seq.calib), read_poses(seq.poses_tum)
    state = method.init_state()
    frames = zip(open_frames(seq.left).iter_frames(0, 2), open_frames(seq.right).iter_frames(0, 2))
    for (i, left), (_, right) in frames:
        if i < FLOP_FRAME:
            _, state = method.step(left, right, state, calib, traj[i])
        else:
            _, counted = count_flops(method.step, left, right, state, calib, traj[i])
    assert comp["flop_per_frame"] == counted.total > 0
    assert row["accuracy"] is None and row["memory"]["peak_rss_bytes"] > 0


def test_cli_refuses_what_no_method_can_run_and_fails_when_no_row_ran(tmp_path: Path, stereo_sequence) -> None:  # noqa: ANN001
    """--size 8x8 passed and every row then failed; a --weights typo ran as 'skipped'; a bench in
    which no row ran exited 0."""
    runner = CliRunner()
    res = runner.invoke(cli, ["bench", "--size", "8x8", "-o", str(tmp_path / "a")])
    assert res.exit_code == 2 and "expected WIDTHxHEIGHT from 32x16 to 8192 px a side" in res.output, res.output
    res = runner.invoke(cli, ["bench", "--weights", str(tmp_path / "nope.pt"), "-o", str(tmp_path / "a")])
    assert res.exit_code == 2 and "does not exist" in res.output and not (tmp_path / "a").exists(), res.output
    for name in ("poses_tum.txt", "poses_kitti.txt"):  # the temporal method needs them: its one row is skipped
        (stereo_sequence.root / name).unlink()
    res = runner.invoke(cli, ["bench", "--no-synth", "--data", str(stereo_sequence.root), "--methods", "tcstereo",
                              "--frames", "2", "-q", "-o", str(tmp_path / "b")])
    assert res.exit_code == 1 and "no method was run and scored on any sequence (1 row failed or was skipped)" in res.output, res.output
    assert (tmp_path / "b" / "results.json").is_file()  # the tables that say why are written


def test_ground_truth_views_keep_out_of_view_masks_and_names_are_the_folders_own(tmp_path: Path, make_sequence) -> None:  # noqa: ANN001
    """A --data folder's occluded pixels left out oov/ (noc EPE 2.180 in bench, 1.436 in eval on an
    audit's sequence), and --data . or .. gave the name '' or '..', putting its runs outside runs/."""
    from tcstereo_cli.bench import _data_sequence, _gt_view

    root = tmp_path / "seq"
    for sub in ("disp", "occ", "oov"):
        (root / sub).mkdir(parents=True)
        for k in range(3):
            (root / sub / f"{k:06d}.png").write_bytes(b"x")
    view = _gt_view(root, 2, tmp_path / "view")
    assert sorted(p.name for p in (view / "oov").iterdir()) == ["000000.png", "000001.png"]
    seq = make_sequence(tmp_path / "mine")
    config = BenchConfig(out_dir=tmp_path / "out", methods=("sgbm",), synth=(), data=(seq.root,), frames=2)
    inside = seq.root / "left"
    assert _data_sequence(config, inside / "..").name == "mine"


def test_an_interrupted_measurement_takes_its_child_down(monkeypatch) -> None:  # noqa: ANN001
    """A SIGTERM (taken as Ctrl-C) to bench left its worker running and writing results."""
    import os
    import subprocess
    import sys

    from tcstereo_cli import perf

    started: list[subprocess.Popen] = []
    real = subprocess.Popen

    def popen(*args, **kwargs):  # noqa: ANN002, ANN003
        started.append(real(*args, **kwargs))
        return started[-1]

    def interrupted(seconds: float) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(perf.subprocess, "Popen", popen)
    monkeypatch.setattr(perf.time, "sleep", interrupted)
    with pytest.raises(KeyboardInterrupt):
        perf.run_measured([sys.executable, "-c", "import time; time.sleep(60)"])
    with pytest.raises(ProcessLookupError):
        os.kill(started[0].pid, 0)


def _efficiency_row(precision: str, flop_per_frame: float, ms_per_frame: float) -> dict:
    """The parts of a result row that :func:`_add_efficiency` reads."""
    return {"label": "net", "sequence": "s", "status": "ok", "reason": None, "notes": [],
            "speed": {"ms_per_frame": ms_per_frame}, "memory": None,
            "compute": {"flop_per_frame": flop_per_frame, "precision": precision}}


def test_a_bf16_run_on_a_cpu_without_bf16_units_is_measured_against_the_fp32_rate() -> None:
    """bf16 on this AVX2 CPU: torch.mm's bf16 GEMM ran at 1.2 GFLOP/s while the raft-n5 network's bf16
    convolutions (oneDNN computes them in fp32) did 11.9 GFLOP in 9.44 s: 105 % of the bf16 rate."""
    row = _efficiency_row("bf16", 11.9e9, 9440.6)
    _add_efficiency(row, {"fp32": {"flop_per_s": 21.0e9}, "bf16": {"flop_per_s": 1.2e9}})
    comp = row["compute"]
    assert (comp["rate_dtype"], comp["rate_flop_per_s"]) == ("fp32", 21.0e9)
    assert comp["efficiency"] == pytest.approx(11.9e9 / 9.4406 / 21.0e9)  # 6.0 %, not 105 %
    assert row["notes"] == ["efficiency against the fp32 rate, faster here than bf16 products (1 GFLOP/s): "
                            "its operators may run in fp32"]
    row = _efficiency_row("bf16", 11.9e9, 9440.6)  # a CPU with AMX: the bf16 rate is the limit
    _add_efficiency(row, {"fp32": {"flop_per_s": 0.5e12}, "bf16": {"flop_per_s": 2.0e12}})
    assert row["compute"]["rate_dtype"] == "bf16" and row["notes"] == []


def test_an_efficiency_above_100_percent_is_marked_and_explained() -> None:
    row = _efficiency_row("fp32", 30e9, 1000.0)
    _add_efficiency(row, {"fp32": {"flop_per_s": 20e9}, "bf16": {"flop_per_s": 2e9}})
    assert row["compute"]["efficiency"] == pytest.approx(1.5)
    assert row["notes"] == ["† efficiency 150 % is above 100 % by the counting convention: convolutions are counted as "
                            "direct ones (2 FLOP per multiply-add) and a faster algorithm (Winograd, FFT) does fewer, "
                            "or the machine was busier while the yardstick ran"]
    doc = {"results": [row], "sequences": [{"name": "s", "gt": None}]}
    _, head, rows = summary_tables(doc)[1]
    assert rows[0][head.index("efficiency %")] == "150.0†"
    assert result_notes(doc)[0] == f"net on s: ok: {row['notes'][0]}"


def test_the_yardstick_measures_every_precision_a_method_ran_in() -> None:
    """An fp16 run on a CPU was measured against the fp32 rate (fp16 was only measured on CUDA); on CUDA
    the fp32 networks' convolutions run on TF32 tensor cores, which an fp32 GEMM does not use."""
    import torch

    from tcstereo_cli.bench import _rate_dtypes

    assert _rate_dtypes("cpu", {"fp16"}) == ("fp32", "bf16", "fp16")
    assert _rate_dtypes("cpu", {"fp32"}) == ("fp32", "bf16")
    tf32 = ("tf32",) if torch.backends.cudnn.allow_tf32 else ()
    assert _rate_dtypes("cuda:0", {"bf16", "fp32"}) == ("fp32", "bf16", *tf32)


def test_plots_without_ground_truth_are_left_out_and_say_why(tmp_path: Path, stereo_sequence,  # noqa: ANN001
                                                              sgbm_bench: tuple[Path, Path, dict]) -> None:
    """A --data folder without disp/ got both plots drawn with empty axes."""
    out = tmp_path / "out"
    result = run_bench(BenchConfig(out_dir=out, methods=("sgbm",), synth=(), data=(stereo_sequence.root,), frames=2))
    assert not (out / "plots").exists()
    doc = json.loads((out / "results.json").read_text())
    assert [(p["name"], p["file"], p["left_out"]) for p in doc["plots"]] == [
        (name, None, {"seq": "it has no ground truth (disp/)"}) for name in ("accuracy_vs_time.png", "temporal_dd.png")]
    said = "plots/temporal_dd.png not written, no sequence has data (seq: it has no ground truth (disp/))"
    assert said in result_notes(result)
    md = (out / "results.md").read_text()
    assert f"- {said}" in md and "![" not in md
    # a sequence with ground truth beside one without: one panel, and a line for the one left out
    from tcstereo_cli.bench import _plot_record, _plots

    _, _, with_gt = sgbm_bench
    both = copy.deepcopy(with_gt)
    both["sequences"].append({**both["sequences"][0], "name": "bare", "gt": None})
    both["results"].append({**both["results"][0], "sequence": "bare", "accuracy": None, "temporal": None,
                            "per_pair": []})
    both["plots"] = _plot_record(both)
    pngs = _plots(both, tmp_path)
    assert sorted(p.name for p in pngs) == ["accuracy_vs_time.png", "temporal_dd.png"]
    assert {cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR).shape[1] for b in pngs.values()} == {500}
    assert "plots/accuracy_vs_time.png has no panel for bare: it has no ground truth (disp/)" in result_notes(both)


def test_a_rerun_into_the_same_folder_leaves_only_its_own_outputs(tmp_path: Path, stereo_sequence,  # noqa: ANN001
                                                                  sgbm_bench: tuple[Path, Path, dict]) -> None:
    """A rerun kept the earlier bench's plots it did not redraw, and its run folders."""
    _, earlier, _ = sgbm_bench
    out = tmp_path / "out"
    shutil.copytree(earlier, out, symlinks=True)
    assert (out / "plots" / "temporal_dd.png").is_file() and (out / "runs" / "plane" / "sgbm").is_dir()
    (out / "plots" / "mine.png").write_bytes(b"not bench's")
    (out / "runs" / "plane" / "notes.txt").write_text("mine")
    (out / "runs" / "plane" / "tcstereo").mkdir()  # a folder bench did not write: no bench_job.json
    run_bench(BenchConfig(out_dir=out, methods=("sgbm",), synth=(), data=(stereo_sequence.root,), frames=2))
    assert sorted(p.name for p in (out / "plots").iterdir()) == ["mine.png"]
    assert sorted(p.name for p in (out / "runs" / "plane").iterdir()) == ["notes.txt", "tcstereo"]
    assert (out / "runs" / "seq" / "sgbm" / "bench_job.json").is_file()
    assert (out / "data").is_dir()  # the cache stays


def test_a_rerun_stopped_midway_leaves_no_results_listing_what_it_wiped(tmp_path: Path, monkeypatch,
                                                                        sgbm_bench: tuple[Path, Path, dict]) -> None:
    """Ctrl-C in a rerun after a method's run folder was wiped left the earlier results.json and
    results.md listing that run as ok (the audit's EPE 3.064 for a folder of one frame)."""
    import tcstereo_cli.bench as bench

    seq_root, earlier, _ = sgbm_bench
    out = tmp_path / "out"
    shutil.copytree(earlier, out, symlinks=True)
    run_one = bench._run_one

    def stopped(config, spec, seq):  # noqa: ANN001, ANN202 - the run folder is wiped, then Ctrl-C
        shutil.rmtree(config.out_dir / "runs" / seq.name / spec.key, ignore_errors=True)
        raise KeyboardInterrupt

    monkeypatch.setattr(bench, "_run_one", stopped)
    config = BenchConfig(out_dir=out, methods=("sgbm",), synth=(), data=(seq_root,), frames=3)
    with pytest.raises(KeyboardInterrupt):
        run_bench(config)
    assert not (out / "results.json").exists() and not (out / "results.md").exists()
    monkeypatch.setattr(bench, "_run_one", run_one)
    run_bench(config)  # the rerun after it writes them again
    assert json.loads((out / "results.json").read_text())["results"][0]["status"] == "ok"


def test_options_that_do_not_apply_are_refused(tmp_path: Path, stereo_sequence) -> None:  # noqa: ANN001
    """--size with --no-synth, --weights / --raft-weights without their methods and the network options
    with sgbm alone were accepted and silently did nothing."""
    ckpt = tmp_path / "w.pt"
    ckpt.write_bytes(b"x")
    base = ["bench", "--no-synth", "--data", str(stereo_sequence.root), "--frames", "2", "-q", "-o", str(tmp_path / "o")]
    cases = {
        ("--size", "64x48", "--methods", "sgbm"):
            "--size sets the synthetic sequences, and --no-synth runs none (--data sequences keep their size)",
        ("--weights", str(ckpt), "--methods", "sgbm,raft-n5"):
            "--weights is TC-Stereo's checkpoint; --methods raft-n5,sgbm runs no TC-Stereo method",
        ("--raft-weights", str(ckpt), "--methods", "tcstereo"):
            "--raft-weights is the baseline's checkpoint; --methods tcstereo runs no raft method",
        ("--precision", "bf16", "--methods", "sgbm"): "--precision applies to the networks; --methods sgbm runs none",
        ("--compile", "--methods", "sgbm"): "--compile applies to the networks; --methods sgbm runs none",
        ("--device", "cpu", "--methods", "sgbm"): "--device applies to the networks; --methods sgbm runs none",
    }
    for extra, message in cases.items():
        res = CliRunner().invoke(cli, [*base, *extra])
        assert res.exit_code == 2 and f"Error: {message}" in res.output, (extra, res.output)
        assert not (tmp_path / "o").exists()
