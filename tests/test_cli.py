"""The `fistd` command line."""

import re
import subprocess
import sys

from fistd.cli import main


def test_demo_reports_contacts_and_coverage(capsys):
    assert main(["demo", "--quiet", "--pokes", "12", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    touched = int(re.search(r"(\d+) of 12 pokes touched", out).group(1))
    cover = float(re.search(r"coverage reached: ([\d.]+)%", out).group(1))
    assert 6 <= touched <= 12 and 2.0 < cover < 100.0


def test_objects_lists_all_78_with_masses(capsys):
    assert main(["objects"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("78 YCB objects")
    assert re.search(r"025_mug\s+0\.1180\s+published", out)


def test_unknown_object_is_a_clear_error():
    r = subprocess.run(
        [sys.executable, "-m", "fistd.cli", "demo", "--object", "mugg"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert "closest valid ids: 025_mug" in r.stderr
