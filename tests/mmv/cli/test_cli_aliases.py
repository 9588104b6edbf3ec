"""Option names carry their units; the old spellings still work and stay out of --help."""

from __future__ import annotations

import re

import click
import pytest
from click.testing import CliRunner

from mmv.cli import main
from mmv.cli.main import all_commands
from mmv.cli.output import AliasedOption

# new name: old spelling, per command. A rename must keep its old spelling working.
RENAMED = {
    "simulate": {"--alpha-deg": "--alpha", "--beta-deg": "--beta",
                 "--distance-mm": "--distance", "--square-mm": "--square",
                 "--marker-mm": "--marker", "--board-roll-deg": "--board-roll",
                 "--arm-tilt-deg": "--arm-tilt", "--arm-roll-range-deg": "--arm-roll-range",
                 "--arm-translation-noise-mm": "--arm-translation-noise",
                 "--arm-rotation-noise-deg": "--arm-rotation-noise",
                 "--encoder-resolution-deg": "--encoder-resolution",
                 "--motion-error-deg": "--motion-error", "--blur-px": "--blur",
                 "--corner-noise-px": "--corner-noise"},
    "capture": {"--alpha-deg": "--alpha", "--beta-deg": "--beta", "--square-mm": "--square",
                "--distance-mm": "--distance", "--motion-error-deg": "--motion-error"},
    "measure": {"--min-ray-angle-deg": "--min-ray-angle",
                "--ransac-threshold-mm": "--ransac-threshold"},
    "import": {"--square-mm": "--square", "--marker-mm": "--marker"},
}


def _aliased(command: click.Command) -> dict[str, str]:
    return {p.opts[0]: alias for p in command.params if isinstance(p, AliasedOption)
            for alias in p.hidden_aliases}


def test_the_renames_are_these():
    found = {name: _aliased(cmd) for name, cmd in all_commands().items() if _aliased(cmd)}
    assert found == RENAMED


@pytest.mark.parametrize("command", sorted(RENAMED))
def test_help_shows_the_new_names_only(command):
    text = CliRunner().invoke(main, [command, "--help"]).output
    for new, old in RENAMED[command].items():
        assert new in text
        assert not re.search(rf"{re.escape(old)}(?![-\w])", text), old


@pytest.mark.parametrize("command", sorted(RENAMED))
def test_old_and_new_spellings_parse_alike(command):
    cmd = all_commands()[command]
    for new, old in RENAMED[command].items():
        (param,) = [p for p in cmd.params if p.opts[0] == new]
        values = []
        for spelling in (new, old):
            ctx = cmd.make_context(command, ["OUT", spelling, "7.5"], resilient_parsing=True)
            values.append(ctx.params[param.name])
        assert values == [7.5, 7.5], (new, old)


def test_a_session_from_old_spellings_is_the_same_bytes(tmp_path):
    common = ["--groups", "2", "--measure", "0", "--poses-only", "--seed", "3"]
    old = ["--alpha", "8", "--beta", "9", "--distance", "650", "--square", "25",
           "--encoder-resolution", "0.02", "--motion-error", "0.02", "--corner-noise", "0.2"]
    new = ["--alpha-deg", "8", "--beta-deg", "9", "--distance-mm", "650", "--square-mm", "25",
           "--encoder-resolution-deg", "0.02", "--motion-error-deg", "0.02",
           "--corner-noise-px", "0.2"]
    for name, args in (("old", old), ("new", new)):
        r = CliRunner().invoke(main, ["simulate", str(tmp_path / name), *common, *args])
        assert r.exit_code == 0, r.output
    for f in ("dataset.json", "truth.json"):
        assert (tmp_path / "old" / f).read_bytes() == (tmp_path / "new" / f).read_bytes()
    default = CliRunner().invoke(main, ["simulate", str(tmp_path / "d"), *common])
    assert default.exit_code == 0
    assert (tmp_path / "d" / "truth.json").read_bytes() != \
        (tmp_path / "new" / "truth.json").read_bytes()  # the options did take effect
