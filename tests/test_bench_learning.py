"""benchmarks/bench_learning.py end to end in its smoke mode (tiny sets, one step), so the benchmark cannot rot."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_learning.py"


@pytest.mark.slow
def test_smoke_run_writes_the_page_with_measured_and_paper_rows(tmp_path):
    doc = tmp_path / "docs" / "learning.md"
    r = subprocess.run([sys.executable, str(SCRIPT), "--smoke", "--work", str(tmp_path / "work"), "--doc", str(doc)],
                       capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    text = doc.read_text()
    assert "| untrained (max_steps=0) |" in text and "| PMMD |" in text
    assert "| without Local Translation Feature |" in text and "baseline: GT meshes + CRMH" in text
    assert "The paper's published Table 4" in text and "| PMMD | 58.3 | 78.7 | 853.5 | 871.4 |" in text
    assert "not resolved" in text or "no GPE to compare" in text  # one seed resolves nothing, and says so
    assert (doc.parent / "learning-curves.png").stat().st_size > 1000
