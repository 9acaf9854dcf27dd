"""The examples run (issue 22): ``examples/first_plan.py`` goes from a scenario to a
DataFrame, a plot and a plan; the test runs it as a user would, in its quick size."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_first_plan_example_runs(tmp_path) -> None:
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "first_plan.py"), "--quick",
                           "--out", str(tmp_path)], capture_output=True, text=True,
                          timeout=600, cwd=tmp_path, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout
    assert "4 cells x 2 replications x 2 controllers" in out
    assert "'network.n_servers': 2, 'network.load_lambda,network.load_mu': 2" in out
    assert (tmp_path / "cost_vs_servers.png").stat().st_size > 10_000
    assert "SLA: " in out and "0.9 x MPC" in out  # the plan's table
    assert "label  n_servers  decision" in out  # the plan's to_frame()
    assert (tmp_path / "example.db").exists()
