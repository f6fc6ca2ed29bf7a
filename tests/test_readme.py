"""The README's two set-up commands are the ones CI runs."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _setup_commands(readme: str) -> list[str]:
    # The set-up commands are the ```bash blocks right under the "Set up" heading.
    section = readme.split("## Set up", 1)[1].split("\n## ", 1)[0]
    return [block.strip() for block in re.findall(r"```bash\n(.*?)```", section, flags=re.S)]


def test_readme_has_exactly_two_setup_commands_and_ci_runs_them() -> None:
    readme = (ROOT / "README.md").read_text()
    commands = _setup_commands(readme)
    assert len(commands) == 2, commands
    ci = (ROOT / ".ci" / "run").read_text()
    for command in commands:
        assert "\n" not in command, f"set-up command must be one line: {command!r}"
        assert command in ci, f".ci/run does not run the README command: {command}"
