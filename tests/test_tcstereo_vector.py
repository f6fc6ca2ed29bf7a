"""The full official model on the compat vector's 3-frame sequence (SPEC section 7).

Each frame is checked on its own: frames 1 and 2 start from the *reference's* state of
the frame before (its ``flow_q``, hidden states and ``fmap1``), not from ours. Chained,
the forward warp amplifies the rounding of the frame before (~35x into frame 1, more into
the badly conditioned frame 2), and two fp32 implementations on CPUs with different
kernels round differently: chained on an AVX2-only CPU (oneDNN's AVX2 convolutions) our
frame-1 disparity was 1.2e-3 px from the reference's and frame 2's worst relative error
1.7e-2 from its fp64 run, while the same code from the reference's state is 4.4e-4 px and
3.0e-3 off; on an AVX-512 CPU the chained frame 1 was 4.8e-4 px off with 2 threads and
1.5e-3 with 1. That a stream hands its own state on as the reference does is checked
in ``test_method_tcstereo.py`` (the predictor and ``tcstereo run`` against this model).
The vector was generated with 2 intra-op threads; the runs here use 2 as well.
"""

import pytest
import torch

from tcstereo_cli.geometry.warp import invert_rigid
from tcstereo_cli.model.tcstereo import TemporalInput


@pytest.fixture(scope="module")
def run(compat_vector, official_model):
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        return compat_vector, _run_from_reference_states(compat_vector, official_model)
    finally:
        torch.set_num_threads(threads)


def _run_from_reference_states(v, model):
    """Frame 0 from scratch; frame ``k > 0`` from the reference's outputs of frame ``k - 1``."""
    outs = []
    for k in range(3):
        temporal = None
        if k > 0:
            p = f"frame{k - 1}/"
            T, T_prev = v["input/T_world_to_cam"][k], v["input/T_world_to_cam"][k - 1]
            temporal = TemporalInput(-v[p + "flow_q"], [v[f"{p}net_list/{l}"] for l in range(3)], v[p + "fmap1"],
                                     T @ invert_rigid(T_prev), v["input/K"], v["input/baseline"])
        with torch.no_grad():
            outs.append(model(v["input/left"][k], v["input/right"][k], temporal, iters=5))
    return outs


def maxdiff(a, b):
    return (a.float() - b.float()).abs().max().item()


@pytest.mark.parametrize("k", [0, 1])
def test_frames_0_and_1_within_spec_tolerance(run, k):
    v, outs = run
    out, p = outs[k], f"frame{k}/"
    assert out.disp.shape == (1, 1, 96, 160)
    assert maxdiff(out.disp, v[p + "disp"]) <= 1e-3
    assert maxdiff(-out.disp_q, v[p + "flow_q"]) <= 5e-4
    for l in range(3):
        assert maxdiff(out.net_list[l], v[p + f"net_list/{l}"]) <= 2e-4
    assert maxdiff(out.fmap1, v[p + "fmap1"]) <= 1e-4
    a = out.aux
    for name in ("sparse_disp", "cost", "disp_init", "disp_mono", "w"):
        assert maxdiff(a[name], v[p + name]) <= 5e-4, name
    assert torch.equal(a["sparse_mask"], v[p + "sparse_mask"])
    for i in range(5):
        assert maxdiff(a["disp_q_iters"][i], v[p + "disp_q_iters"][i]) <= 5e-4
        assert maxdiff(a["refined_iters"][i], v[p + "refined_iters"][i]) <= 5e-4
        assert maxdiff(a["delta_flow_iters"][i], v[p + "delta_flow_iters"][i]) <= 5e-4
    for l in range(3):
        assert maxdiff(a["completor_net"][l], v[p + f"completor_net/{l}"]) <= 2e-4
        assert maxdiff(a["fused_net"][l], v[p + f"fused_net/{l}"]) <= 2e-4
    # reference vs fp64 run: we are as close as the reference's own fp32 is
    assert maxdiff(out.disp, v["ref64/" + p + "disp"]) <= 1e-3


def test_frame1_temporal_intermediates(run):
    v, outs = run
    a = outs[1].aux
    assert outs[1].fell_back is False
    assert torch.equal(a["warped_mask"], v["frame1/warped_mask"])
    assert outs[1].coverage.item() == pytest.approx(v["frame1/warped_mask"].mean().item())
    assert maxdiff(a["warped_disp"], v["frame1/warped_disp"]) <= 5e-4
    assert maxdiff(a["warped_fmap1"], v["frame1/warped_fmap1"]) <= 5e-4
    assert maxdiff(a["backward_grid"], v["frame1/backward_grid"]) <= 1e-3
    for l in range(3):
        assert maxdiff(a["warped_net"][l], v[f"frame1/warped_net/{l}"]) <= 2e-4


def test_frame2_within_spec_tolerance(run):
    v, outs = run
    out = outs[2]
    ref = v["frame2/disp"]
    err = (out.disp - ref).abs()
    assert torch.quantile(err.flatten(), 0.99).item() <= 0.05
    assert (err / (1 + ref.abs())).max().item() <= 1e-2
    assert torch.equal(out.aux["warped_mask"], v["frame2/warped_mask"])
