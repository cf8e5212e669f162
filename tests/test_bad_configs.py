"""Every malformed task file in tests/bad_configs/ is rejected before anything runs.

Each file starts with ``# expect: KEY | MESSAGE`` (KEY ``-`` for file-level problems): the one
line printed must name the file, that key path and that message; the exit code is 2 and the
output folder is never created.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from qp_gaze.cli import main

BAD = Path(__file__).parent / "bad_configs"
# Files whose error is about a file they name, not about themselves.
NAMES_OTHER_FILE = {"17_missing_robot_file", "24_base_is_a_directory", "25_base_missing",
                    # the calibration file's own errors name it (and the key inside it)
                    "52_calibration_unknown_key", "53_calibration_bad_focal",
                    "54_calibration_other_robot", "55_calibration_unknown_joint"}
NOT_TEXT = {"47_not_utf8": ("-", "cannot be read")}


def _expectation(path: Path) -> tuple[str, str]:
    if path.stem in NOT_TEXT:
        return NOT_TEXT[path.stem]
    first = path.read_text(encoding="utf-8").splitlines()[0] if path.stat().st_size else ""
    if path.stem == "03_empty":
        return "-", "is empty"
    assert first.startswith("# expect: "), f"{path.name} has no expectation line"
    key, _, message = first[len("# expect: "):].partition(" | ")
    return key.strip(), message.strip()


def test_the_readme_states_how_many_there_are():
    """The README's Safety section says how many malformed files are refused: that number is
    the count of files here (add a file, update the README)."""
    readme = (BAD.parents[1] / "README.md").read_text(encoding="utf-8")
    stated = re.findall(r"\((\d+) malformed files in\s+`tests/bad_configs/`", readme)
    assert len(stated) == 1, stated
    assert int(stated[0]) == len(list(BAD.glob("*.yaml"))) >= 30


@pytest.mark.parametrize("path", sorted(BAD.glob("*.yaml")), ids=lambda p: p.stem)
def test_bad_config_is_rejected_with_one_clear_line(path, tmp_path, capsys):
    key, message = _expectation(path)
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert len(err) == 1, err
    line = err[0]
    assert line.startswith("qp-gaze: error: ")
    if key != "-":
        assert f": {key}" in line, line
    assert message in line, line
    if path.stem not in NAMES_OTHER_FILE:
        assert str(path.resolve()) in line, line
    assert not out.exists()
