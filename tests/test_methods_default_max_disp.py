"""A method declares its own default ``max_disp`` where it is registered
(:attr:`MethodEntry.default_max_disp`), rather than every method that takes ``max_disp`` being given
SGBM's 128; bench gives a method the range that default makes."""

from __future__ import annotations

from pathlib import Path

import pytest

from tcstereo_cli.bench import BenchSequence, max_disp_for
from tcstereo_cli.methods import registry
from tcstereo_cli.methods.registry import default_max_disp, get_method_entry, register_method
from tcstereo_cli.methods.sgbm import DEFAULT_MAX_DISP, SGBMMethod


@pytest.fixture
def scratch_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    """Registrations made by a test are dropped after it."""
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))


def _unmeasured(root: Path, width: int) -> BenchSequence:
    """A bench sequence ``width`` px wide without ground truth."""
    return BenchSequence("x", root, root, root, 3, (width, width * 3 // 4), None, None, None, "data")


def test_sgbm_declares_its_default_where_it_is_registered():
    assert get_method_entry("sgbm").default_max_disp == default_max_disp("sgbm") == 128.0
    assert DEFAULT_MAX_DISP == SGBMMethod().max_disp == SGBMMethod(max_disp=None).max_disp == 128.0
    assert default_max_disp("tcstereo") is None  # takes no max_disp
    assert default_max_disp("removed-since") is None  # a run.json's method no longer registered


def test_a_method_declares_its_own_default_and_bench_scales_it(scratch_registry, tmp_path):
    register_method("wide", lambda max_disp=256.0: SGBMMethod(max_disp), "test", options=("max_disp",),
                    default_max_disp=256.0)
    register_method("quiet", lambda max_disp=None: SGBMMethod(max_disp), "test", options=("max_disp",))
    assert default_max_disp("wide") == 256.0 and default_max_disp("quiet") is None  # not SGBM's 128
    seq = _unmeasured(tmp_path, 1280)
    assert (max_disp_for(seq, "wide"), max_disp_for(seq, "sgbm")) == (512.0, 256.0)
    assert max_disp_for(seq, "quiet") is None and max_disp_for(seq, "tcstereo") is None


@pytest.mark.parametrize("options, default, said", [
    ((), 64.0, "default_max_disp is given, but max_disp is not one of its options"),
    (("max_disp",), 0.0, "default_max_disp must be a number > 0, got 0.0"),
    (("max_disp",), float("inf"), "default_max_disp must be a number > 0, got inf"),
    (("max_disp",), "128", "default_max_disp must be a number > 0, got '128'"),
])
def test_a_default_that_cannot_be_is_refused_at_registration(scratch_registry, options, default, said):
    with pytest.raises(ValueError) as err:
        register_method("odd", lambda **kw: SGBMMethod(), "test", options=options, default_max_disp=default)
    assert str(err.value) == f"method 'odd': {said}"
    assert "odd" not in registry.available_methods()
