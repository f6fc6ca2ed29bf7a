"""Measurement utilities: FLOP counts worked out by hand, efficiency arithmetic, child peak memory."""

from __future__ import annotations

import statistics
import sys

import pytest
import torch

from tcstereo_cli.perf import (
    compute_efficiency,
    count_flops,
    machine_info,
    matmul_rate,
    peak_rss_bytes,
    run_measured,
)


@pytest.mark.parametrize("bias", [False, True])
def test_linear_flops_are_two_in_out_batch(bias: bool) -> None:
    lin = torch.nn.Linear(7, 5, bias=bias)
    x = torch.randn(3, 7)
    y, f = count_flops(lin, x)
    assert f.total == 2 * 7 * 5 * 3  # the bias add is element-wise work, not counted
    assert sum(f.by_operator.values()) == f.total
    torch.testing.assert_close(y, lin(x))  # the call's own result comes back


def test_conv_flops_by_hand() -> None:
    # 3 output channels x 4 x 5 output pixels, each a dot product of 2 * 3 * 3 = 18 terms
    conv = torch.nn.Conv2d(2, 3, kernel_size=3, padding=1, bias=False)
    _, f = count_flops(conv, torch.zeros(1, 2, 4, 5))
    assert f.total == 2 * (3 * 4 * 5) * 18 == 2160
    assert list(f.by_operator) == ["aten.convolution"]


def test_flops_of_matmul_chain_and_elementwise_ops() -> None:
    a, b, c = torch.ones(4, 6), torch.ones(6, 2), torch.ones(2, 3)

    def fn() -> torch.Tensor:
        return torch.relu((a @ b) @ c) + 1.0

    out, f = count_flops(fn)
    assert f.total == 2 * 4 * 6 * 2 + 2 * 4 * 2 * 3 == 144
    assert float(out[0, 0]) == 6.0 * 2.0 + 1.0


def test_compute_efficiency_is_flop_over_time_over_rate() -> None:
    assert compute_efficiency(1.0e9, 0.5, 4.0e9) == pytest.approx(0.5)
    assert compute_efficiency(1.21e12, 1.0, 1.8e12) == pytest.approx(1.21 / 1.8)
    for bad in [(None, 1.0, 1.0), (1.0, 0.0, 1.0), (1.0, 1.0, None), (0, 1.0, 1.0), (1.0, float("nan"), 1.0)]:
        assert compute_efficiency(*bad) is None


def test_matmul_rate_picks_the_side_from_the_time_of_one_product() -> None:
    # a sample of 0.5 s: a 256-side product (~2 ms) is under a tenth of it, so the side doubles, up to max_n
    assert matmul_rate("cpu", "fp32", max_n=512, repeats=1, sample_s=0.5).n == 512
    # any product takes longer than a tenth of 1 ns: the side stays at its start
    assert matmul_rate("cpu", "fp32", max_n=2048, repeats=1, sample_s=1e-9).n == 256
    assert matmul_rate("cpu", "fp32", max_n=100, repeats=1, sample_s=1e-9).n == 100
    assert matmul_rate("cpu", "fp32", n=64, max_n=32, repeats=1, sample_s=1e-9).n == 64  # an explicit n wins
    with pytest.raises(ValueError, match="max_n"):
        matmul_rate("cpu", "fp32", max_n=0)


def test_matmul_rate_reports_median_of_its_samples() -> None:
    r = matmul_rate("cpu", "fp32", n=64, repeats=3, sample_s=0.005)
    assert (r.device, r.dtype, r.n) == ("cpu", "fp32", 64)
    assert len(r.samples) == 3 and r.products_per_sample >= 1
    assert r.flop_per_s == statistics.median(r.samples) > 0
    assert r.to_dict()["samples"] == list(r.samples)
    with pytest.raises(ValueError, match="dtype"):
        matmul_rate("cpu", "int8", n=8)
    with pytest.raises(ValueError, match="repeats"):
        matmul_rate("cpu", "fp32", n=8, repeats=0)


def test_child_peak_memory_sees_what_the_child_allocates() -> None:
    touch = "import numpy as np; a = np.ones({n}, dtype=np.uint8); print(int(a.sum()))"
    small = run_measured([sys.executable, "-c", touch.format(n=1)])
    big = run_measured([sys.executable, "-c", touch.format(n=200 * 2**20)])
    assert small.returncode == big.returncode == 0
    assert big.stdout.strip() == str(200 * 2**20)
    assert big.peak_rss_bytes - small.peak_rss_bytes > 190 * 2**20
    assert big.peak_rss_bytes < big.ru_maxrss_bytes + 1  # ru_maxrss also counts the fork copy of this process
    assert small.peak_rss_bytes < 200 * 2**20


def test_run_measured_exit_status_stderr_and_timeout() -> None:
    r = run_measured([sys.executable, "-c", "import sys; print('bad', file=sys.stderr); sys.exit(3)"])
    assert r.returncode == 3 and r.stderr.strip() == "bad" and not r.timed_out
    r = run_measured([sys.executable, "-c", "import time; time.sleep(30)"], timeout_s=0.5)
    assert r.timed_out and r.returncode == -9


def test_peak_rss_and_machine_info() -> None:
    assert peak_rss_bytes() > 10 * 2**20  # this interpreter with torch loaded
    info = machine_info("cpu")
    assert info["cpu_cores"] >= 1 and info["torch"] == torch.__version__ and info["gpu"] is None


def test_matmul_rate_grows_the_side_past_products_of_a_tenth_of_a_sample(monkeypatch) -> None:  # noqa: ANN001
    """On this 2-core CPU a 512-side product took just over a tenth of a quick sample (0.1 s), so the fp32
    yardstick was measured at n = 512: 10.8 GFLOP/s where n = 1024 ran at 21, doubling every efficiency."""
    import time

    from tcstereo_cli import perf

    clock = iter(range(10**6))
    monkeypatch.setattr(perf.time, "perf_counter", lambda: 0.013 * next(clock))  # every product "takes" 13 ms
    r = matmul_rate("cpu", "fp32", max_n=512, repeats=1, sample_s=0.1)
    monkeypatch.setattr(perf.time, "perf_counter", time.perf_counter)
    assert r.n == 512  # 13 ms is under half of the 0.1 s sample: the side still doubles
    assert matmul_rate("cpu", "fp32", max_n=2048, repeats=1, sample_s=1e-9).n == 256


def test_tf32_is_measured_on_cuda_only_and_leaves_the_matmul_precision_as_it_was() -> None:
    with pytest.raises(ValueError, match="tf32 is a CUDA tensor-core mode, not available on cpu"):
        matmul_rate("cpu", "tf32", n=8)
    before = torch.get_float32_matmul_precision()
    torch.set_float32_matmul_precision("medium")
    try:
        matmul_rate("cpu", "fp32", n=8, repeats=1, sample_s=1e-3)
        assert torch.get_float32_matmul_precision() == "medium"
    finally:
        torch.set_float32_matmul_precision(before)


def test_yardstick_rate_is_the_fastest_arithmetic_the_operators_may_use() -> None:
    from tcstereo_cli.perf import yardstick_rate

    assert yardstick_rate("bf16", {"fp32": 21e9, "bf16": 1.2e9}) == ("fp32", 21e9)  # AVX2: bf16 computed in fp32
    assert yardstick_rate("bf16", {"fp32": 0.5e12, "bf16": 2e12}) == ("bf16", 2e12)  # AMX
    assert yardstick_rate("fp32", {"fp32": 60e12, "tf32": 400e12, "bf16": 800e12}) == ("tf32", 400e12)  # no bf16
    assert yardstick_rate("fp16", {"fp32": 1e9, "fp16": 1e9}) == ("fp16", 1e9)  # a tie: its own
    assert yardstick_rate("fp16", {"bf16": 1e9}) is None
