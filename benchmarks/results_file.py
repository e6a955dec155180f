"""``benchmarks/results.json``: each benchmark script owns one key and replaces it whole."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results.json"
PAPER_SPECS = ("paper-2d", "paper-10d", "fig3a", "fig3b")  # what make reproduce runs
sys.path.insert(0, str(ROOT))

from orl_cli.utils.atomic import write_text_atomic  # noqa: E402


def save_entry(key: str, entry: dict) -> None:
    """Write ``entry`` under ``key``, stamped with the time, the commit and the load average;
    the other keys stay. The file is replaced atomically."""
    data = json.loads(RESULTS.read_text()) if RESULTS.exists() else {"schema_version": 1}
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    data[key] = {
        "measured": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "commit": head.stdout.strip() or None,
        "load_end": os.getloadavg(),
        "cpus": os.cpu_count(),
        **entry,
    }
    write_text_atomic(RESULTS, json.dumps(data, indent=2) + "\n")
    print(f"wrote {RESULTS.relative_to(ROOT)} (key {key})")
