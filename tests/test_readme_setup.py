"""The README's set-up paragraph: how many tests the default run has (its time is a
measurement of one machine, quoted with its machine, and not checked here)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_readme_counts_the_default_run():
    """"about N tests": within 5 % of what the default run collects (about 15 s)."""
    text = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())
    quoted = int(re.search(r"then runs the tests in two worker processes \(pytest-xdist's "
                           r"`-n 2`; about ([\d,]+) tests", text).group(1).replace(",", ""))
    proc = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q",
                           "-p", "no:cacheprovider"], cwd=ROOT, capture_output=True, text=True)
    found = re.search(r"(\d+)/\d+ tests collected", proc.stdout)
    assert found, proc.stdout[-2000:]
    collected = int(found.group(1))
    assert abs(quoted - collected) <= 0.05 * collected, (quoted, collected)
