"""``tcstereo run`` refuses an option the method does not take in one wording, whichever it is:
``--max-disp`` with the network was ``--max-disp is not used by method 'tcstereo'``, where ``--fill``
or ``--block-size`` with it, and the network's options with SGBM, are ``method 'tcstereo' does not take
--fill (it takes: ...)``; given with another such option, it was the only one named."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli

NETWORK = "--weights, --preset, --iters, --single-frame, --precision, --device, --compile, --net-scale"
SGBM = "--max-disp, --fill, --block-size"


@pytest.mark.parametrize(("method", "given", "refused", "takes"), [
    pytest.param("tcstereo", ("--max-disp", "32"), "--max-disp", NETWORK, id="max-disp"),
    pytest.param("tcstereo", ("--max-disp", "32", "--fill"), "--fill, --max-disp", NETWORK, id="max-disp-and-fill"),
    pytest.param("tcstereo", ("--fill",), "--fill", NETWORK, id="fill"),
    pytest.param("tcstereo", ("--block-size", "7"), "--block-size", NETWORK, id="block-size"),
    pytest.param("sgbm", ("--iters", "3"), "--iters", SGBM, id="iters"),
])
def test_an_option_the_method_does_not_take_is_refused_in_one_wording(stereo_sequence, tmp_path: Path, method: str,
                                                                       given: tuple[str, ...], refused: str,
                                                                       takes: str) -> None:
    seq = stereo_sequence
    out = tmp_path / "out"
    result = CliRunner().invoke(cli, [str(a) for a in ("run", seq.left, seq.right, "--calib", seq.calib, "--method",
                                                       method, *given, "--no-video", "-q", "-o", out)])
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output
    assert result.output.strip().splitlines() == [f"Error: method {method!r} does not take {refused} (it takes: "
                                                  f"{takes})"], result.output
    assert not out.exists()
