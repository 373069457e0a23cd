"""The project's own docs stay true: every number docs/models.md quotes is what the code computes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def test_every_number_docs_models_quotes_is_the_codes():
    proc = subprocess.run([sys.executable, "docs/quoted_numbers.py", "--check"], cwd=REPO, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "every number found" in proc.stdout
