"""``tcstereo train`` as a user meets it: a crop too small for the network, resumes with a
smaller --steps or with changed options, and the option names its messages use."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from test_train_data import _fake_sequence
from test_train_loop import _config
from tcstereo_cli.cli.main import cli
from tcstereo_cli.train.loop import LIBRARY_ONLY_FIELDS, TrainConfig, option_name, train

FREE = "only --steps, --val-every, --ckpt-every, --device and --quiet may change"


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 2-step run of the tiny network, its iterations left to the preset."""
    root = tmp_path_factory.mktemp("cli_train")
    _fake_sequence(root / "seq", 4)
    out = root / "run"
    train(_config(root / "seq", steps=2, iters=None), out, quiet=True)
    return out


def _train(*args: str):  # noqa: ANN202
    return CliRunner().invoke(cli, ["train", *args])


def test_a_crop_too_small_for_the_network_is_refused_in_one_line_before_the_run_folder(tmp_path: Path) -> None:
    """--crop 32x32 raised torch's "Expected more than 1 spatial element" after making the run folder."""
    out = tmp_path / "c10"
    res = _train("--data", "synth", "--batch", "1", "--val-presets", "none", "-q", "--steps", "1",
                 "--crop", "32x32", "--out", str(out))
    assert res.exit_code == 2, res.output
    assert res.output.splitlines()[-1] == (
        "Error: --crop 32x32 leaves 1x1 at the coarsest level of the fast network (1/32 of it), too small for its "
        "instance norm; the smallest that work are 32x64 and 64x32 (see 'cli train --help')")
    assert "Traceback" not in res.output and not out.exists()
    res = _train("--steps", "1", "--val-size", "32x32", "--out", str(out))
    assert res.exit_code == 2 and "Error: --val-size 32x32 leaves 1x1 at" in res.output and not out.exists()


def test_a_resume_below_the_step_of_the_run_says_where_it_is(finished_run: Path) -> None:
    """--resume --steps 1 of a finished 2-step run said "the training run is complete (step 2 of 1)"."""
    res = _train("--out", str(finished_run), "--resume", "--steps", "1")
    assert res.exit_code == 1
    assert res.output == (f"Error: {finished_run}: the run is at step 2, past --steps 1; --steps must be larger "
                          "than 2 to continue it\n")


def test_a_resume_with_changed_options_names_them_and_every_option_that_may_change(finished_run: Path) -> None:
    res = _train("--out", str(finished_run), "--resume", "--iters", "3")
    assert res.exit_code == 1
    assert res.output == f"Error: --resume: --iters 3, but the run was trained with the preset's own (1); {FREE}\n"
    res = _train("--out", str(finished_run), "--resume", "--val-presets", "easy", "--batch", "2")
    assert res.output == (f"Error: --resume: --batch 2, but the run was trained with 1; --val-presets easy, but the "
                          f"run was trained with none; {FREE}\n")
    # --device and --quiet may be given anew: the run is complete, so nothing is done (exit 0)
    res = _train("--out", str(finished_run), "--resume", "--device", "cpu", "--quiet")
    assert res.exit_code == 0 and "the training run is complete (step 2 of 2); nothing was done" in res.output
    res = _train("--out", str(finished_run), "--resume", "--crop", "32x32")
    assert res.exit_code == 2 and "Error: --crop 32x32 leaves 1x1 at" in res.output and "Traceback" not in res.output


def test_the_option_names_of_the_messages_are_the_clis() -> None:
    from dataclasses import fields

    from tcstereo_cli.cli.train import _FIELDS, command

    options = {p.name: next(o for o in p.opts if o.startswith("--")) for p in command.params}
    for param, name in _FIELDS.items():
        assert option_name(name) == options[param]
    assert option_name("device") == options["device"] and option_name("quiet") == options["quiet"]
    assert {f.name for f in fields(TrainConfig)} - set(_FIELDS.values()) == set(LIBRARY_ONLY_FIELDS)
    assert option_name("grad_clip") == "grad_clip"
