"""The full official model on the compat vector's 3-frame sequence (SPEC section 7).

The vector was generated with 2 intra-op threads; the run here uses 2 as well. Frame 1 is
ill-conditioned (the forward warp amplifies frame-0 rounding ~35x): with 1 thread our
frame-1 disparity is 1.5e-3 px from the reference (1.5e-3 from its fp64 run, whose own
fp32 run is 4.6e-4 away), with 2 threads 4.8e-4.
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
        return compat_vector, _run_sequence(compat_vector, official_model)
    finally:
        torch.set_num_threads(threads)


def _run_sequence(v, model):
    outs, prev, prev_T = [], None, None
    for k in range(3):
        T = v["input/T_world_to_cam"][k]
        temporal = None
        if prev is not None:
            temporal = TemporalInput(prev.disp_q, prev.net_list, prev.fmap1, T @ invert_rigid(prev_T),
                                     v["input/K"], v["input/baseline"])
        with torch.no_grad():
            prev = model(v["input/left"][k], v["input/right"][k], temporal, iters=5)
        prev_T = T
        outs.append(prev)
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
    # frame 0 carries ~4e-5 px of rounding into the warp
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
