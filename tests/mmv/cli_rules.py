"""The one rule of issue 13 as a test helper: a command succeeds, or it exits 2 with one line
``mmv: error: ...`` (the last on stderr), no traceback, and no file changed."""

from __future__ import annotations

import hashlib
from pathlib import Path

from click.testing import CliRunner

from mmv.cli import main


def _tree_digest(root: Path) -> dict[str, str]:
    """Every file under ``root`` (links as their target) and its content's hash."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_symlink():
            out[str(p)] = "-> " + str(p.readlink())
        elif p.is_file():
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def assert_refused_or_fine(args: list[str], workspace: Path, must_fail: bool = False):
    """Run ``mmv ARGS`` and hold it to the one rule (see the module docstring)."""
    before = _tree_digest(workspace)
    result = CliRunner().invoke(main, args)
    text = f"mmv {' '.join(map(repr, args))} ->\n{result.output}"
    assert result.exit_code in ((2,) if must_fail else (0, 2)), text + repr(result.exception)
    assert "Traceback" not in result.output, text
    if result.exit_code == 2:
        # The error is one line, and the last: a progress label ("rendering") may come
        # before it, a warning or a second error line may not.
        lines = result.stderr.splitlines()
        assert lines and lines[-1].startswith("mmv: error: "), text
        assert not [ln for ln in lines[:-1] if "error" in ln.lower() or "warn" in ln.lower()
                    or ln.startswith(("Usage", "Try "))], text
        assert _tree_digest(workspace) == before, text
    return result
