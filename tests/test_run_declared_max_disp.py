"""A run gives a method the default ``max_disp`` that its registration declares (scaled with ``--scale``)
and ``--resume`` compares against it, not SGBM's 128 for every method that takes ``max_disp``."""

from __future__ import annotations

import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.methods import registry
from tcstereo_cli.methods.registry import register_method
from tcstereo_cli.methods.sgbm import SGBMMethod
from tcstereo_cli.pipeline import run_sequence
from tcstereo_cli.resume_settings import max_disp_of
from test_run_lifecycle import _config


@pytest.fixture
def given(monkeypatch: pytest.MonkeyPatch) -> list:
    """The ``max_disp`` each ``wide`` (declares 64) and ``quiet`` (declares none) method was built with."""
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    seen: list = []

    def factory(max_disp=None):  # noqa: ANN001, ANN202
        seen.append(max_disp)
        return SGBMMethod(max_disp=16)

    register_method("wide", factory, "test", options=("max_disp",), default_max_disp=64.0)
    register_method("quiet", factory, "test", options=("max_disp",))
    return seen


def test_a_run_scales_the_method_s_own_default(stereo_sequence, tmp_path, given):
    assert (max_disp_of("wide", None), max_disp_of("quiet", None), max_disp_of("sgbm", None)) == (64.0, None, 128.0)
    run_sequence(_config(stereo_sequence, tmp_path / "w", method="wide", max_disp=None, scale=0.5))
    run_sequence(_config(stereo_sequence, tmp_path / "q", method="quiet", max_disp=None, scale=0.5))
    assert given == [32.0, None]  # were 64.0 (128 x 0.5) and 64.0


def test_resume_takes_the_method_s_own_default_as_given(stereo_sequence, tmp_path, given):
    out = tmp_path / "w"
    run_sequence(_config(stereo_sequence, out, method="wide", max_disp=None))
    assert run_sequence(_config(stereo_sequence, out, method="wide", max_disp=64, resume=True)).written == []
    with pytest.raises(InputError, match="--max-disp 64 then 128"):
        run_sequence(_config(stereo_sequence, out, method="wide", max_disp=128, resume=True))
