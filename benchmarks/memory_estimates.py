"""Memory estimates against measured peaks (issue 21, item 4).

For each world size (``orl world random --size K --seed 0``, data uniform, 2-D observations,
N of ``N_OF_SIZE``) this runs, each in a process of its own under ``/usr/bin/time -v``:
``orl world show`` (against ``world_peak_bytes``: the process, the world, its exact planning),
``orl data`` (against ``dataset_peak_bytes``: the process, the world, sampling) and ``orl fit``
of every method below (against ``fit_peak_bytes``: the process, the world, the dataset held,
the fit), and reports estimate / peak RSS. The target is 0.8 <= estimate / peak <= 3 for every
row: generous enough to never refuse what fits, close enough to never refuse what would fit
ten times over. Every child runs with ``ORL_MEMORY_LIMIT=1T`` (an estimate that refused would
not be measured) under an address-space guard of ``--limit-gb``.

    .venv/bin/python benchmarks/memory_estimates.py                 # 15, 100, 200 (~8 min)
    .venv/bin/python benchmarks/memory_estimates.py --sizes 15 100  # a subset (rows merged)
    .venv/bin/python benchmarks/memory_estimates.py --reestimate    # stored peaks, new estimates

``--reestimate`` runs nothing: it prices the stored rows' cases again with this checkout's
formulas (the peaks are what the estimators allocate, which a change of the estimates does not
move; a change of an estimator needs a new measurement).

Results go to ``benchmarks/results.json`` (key ``memory_estimates``), a table to stdout
(``--markdown``: the table of docs/performance.md).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

from orl_cli.datasets.dataset import load_dataset  # noqa: E402
from orl_cli.estimators import parse_method  # noqa: E402
from orl_cli.estimators.memory import fit_peak_bytes  # noqa: E402
from orl_cli.utils.atomic import write_text_atomic  # noqa: E402
from orl_cli.utils.limits import dataset_peak_bytes, world_peak_bytes  # noqa: E402

RESULTS = HERE / "results.json"
N_OF_SIZE = {15: 200, 100: 50_000, 200: 200_000, 400: 200_000, 800: 200_000}  # 400, 800:
# the world's estimate at the sizes of issue 22's terrain worlds (run with --methods and none)
METHODS = ["Single task", "Comp(1)", "Comp(2)", "Comp(CV)", "Sim(fixed)", "Sim(CV)"]
BIN = Path(sys.executable).parent
ORL = str(BIN / "orl")
LOW, HIGH = 0.8, 3.0


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def timed(cmd: list[str], limit_gb: float) -> dict:
    """Run ``cmd`` under ``/usr/bin/time -v``: its peak RSS, wall and CPU seconds."""

    def guard():
        limit = int(limit_gb * 2**30)
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    env = {**os.environ, "ORL_MEMORY_LIMIT": "1T"}
    with tempfile.NamedTemporaryFile(suffix=".time") as rep:
        t0 = time.perf_counter()
        proc = subprocess.run(
            ["/usr/bin/time", "-v", "-o", rep.name, *cmd],
            capture_output=True,
            text=True,
            env=env,
            preexec_fn=guard,
        )
        wall = time.perf_counter() - t0
        report = Path(rep.name).read_text()
    if proc.returncode != 0:
        return {"error": (proc.stderr.strip().splitlines() or ["failed"])[-1], "wall_s": wall}
    kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", report).group(1))
    user = float(re.search(r"User time \(seconds\): ([\d.]+)", report).group(1))
    system = float(re.search(r"System time \(seconds\): ([\d.]+)", report).group(1))
    return {"peak_bytes": kb * 1024, "wall_s": wall, "cpu_s": user + system}


def bench_size(size: int, n: int, tmp: Path, limit_gb: float, methods) -> list[dict]:
    world, data = tmp / f"w{size}.txt", tmp / f"d{size}"
    subprocess.run([ORL, "world", "random", "--size", str(size), "--seed", "0", "--out", world],
                   check=True, capture_output=True)  # fmt: skip
    cmd = [ORL, "data", "--world", str(world), "-n", str(n), "--seed", "0", "--out", str(data)]
    rows = [{"what": "orl world show", **timed([ORL, "world", "show", str(world)], limit_gb)}]
    r = timed(cmd, limit_gb)
    ds = load_dataset(data)
    obs = ds.observations
    dims = dict(
        n_states=ds.world.n_states,
        n_regions=ds.regions.n_regions,
        n_tasks=ds.regions.n_tasks,
        obs_dim=obs.shape[1],
        n=ds.n,
    )
    rows.append({"what": "orl data", **r})
    for label in methods:
        cmd = [ORL, "fit", str(data), "-m", label, "--seed", "0", "--out", str(tmp / "m.parquet")]
        rows.append({"what": f"orl fit {label}", **timed(cmd, limit_gb)})
    for row in rows:
        row.update(size=size, **dims)
        estimate(row)
        print(line(row), flush=True)
    return rows


def estimate(row: dict) -> dict:
    """The row's estimate by this checkout's formulas, and estimate / peak."""
    dims = {k: row[k] for k in ("n_states", "n_regions", "n_tasks", "obs_dim", "n")}
    if row["what"] == "orl world show":
        est = world_peak_bytes(row["size"] ** 2)
    elif row["what"] == "orl data":
        est = dataset_peak_bytes(dims["n_states"], dims["n"], dims["n_regions"], dims["obs_dim"])
    else:
        est = fit_peak_bytes(parse_method(row["what"].removeprefix("orl fit ")), **dims, levels=0)
    row["estimate_bytes"] = est
    if "peak_bytes" in row:
        row["ratio"] = est / row["peak_bytes"]
    return row


def mb(b: float) -> str:
    return f"{b / 2**20:,.0f} MB" if b < 2**30 else f"{b / 2**30:.2f} GB"


def line(r: dict) -> str:
    if "error" in r:
        return f"{r['size']}x{r['size']} {r['what']}: {r['error']}"
    ok = "" if LOW <= r["ratio"] <= HIGH else "  OUT OF RANGE"
    return (
        f"{r['size']:>3}x{r['size']:<3} N={r['n']:<7} {r['what']:<22} estimate "
        f"{mb(r['estimate_bytes']):>9}  peak {mb(r['peak_bytes']):>9}  ratio "
        f"{r['ratio']:.2f}  ({r['wall_s']:.1f} s){ok}"
    )


def markdown(rows: list[dict]) -> str:
    out = ["| world, N | what | estimate | peak RSS | estimate / peak |"]
    out.append("|---|---|---:|---:|---:|")
    for r in rows:
        if "ratio" not in r:
            continue
        n = f"{r['n']:,}".replace(",", " ")
        case = f"{r['size']}×{r['size']}, N = {n}"
        out.append(
            f"| {case} | `{r['what']}` | {mb(r['estimate_bytes'])} | {mb(r['peak_bytes'])} "
            f"| {r['ratio']:.2f} |"
        )
    return "\n".join(out)


def git_head() -> str | None:
    r = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    return r.stdout.strip() or None


def save(rows: list[dict], stamp: bool = True):
    """Into results.json's ``memory_estimates``: rows of this run replace those of the same
    (size, what); the others stay. ``stamp``: the rows were measured now, at this commit."""
    data = json.loads(RESULTS.read_text()) if RESULTS.exists() else {"schema_version": 1}
    old = data.get("memory_estimates", {}).get("rows", [])
    now = {"measured": time.strftime("%Y-%m-%dT%H:%M:%S"), "commit": git_head()}
    new = [{**r, **now} if stamp else r for r in rows]
    seen = {(r["size"], r["what"]) for r in new}
    kept = [r for r in old if (r["size"], r["what"]) not in seen]
    order = ["orl world show", "orl data"] + [f"orl fit {m}" for m in METHODS]
    rank = {w: i for i, w in enumerate(order)}
    merged = sorted(kept + new, key=lambda r: (r["size"], rank.get(r["what"], 99)))
    data["memory_estimates"] = {
        "cpu": cpu_name(),
        "target": [LOW, HIGH],
        "rows": merged,
    }
    write_text_atomic(RESULTS, json.dumps(data, indent=2) + "\n")
    print(f"wrote {RESULTS.relative_to(ROOT)} (key memory_estimates)")
    return merged


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[15, 100, 200], choices=N_OF_SIZE)
    ap.add_argument("--methods", nargs="*", default=METHODS, help="none: world and data only")
    ap.add_argument("--limit-gb", type=float, default=12.0, help="address space of a child")
    ap.add_argument("--no-save", action="store_true")
    ap.add_argument("--markdown", action="store_true", help="print the docs table")
    ap.add_argument("--reestimate", action="store_true", help="stored peaks, new estimates")
    args = ap.parse_args(argv)
    if args.reestimate:
        stored = json.loads(RESULTS.read_text())["memory_estimates"]["rows"]
        rows = [estimate(r) for r in stored]
        for r in rows:
            print(line(r))
        if not args.no_save:
            rows = save(rows, stamp=False)
        if args.markdown:
            print(markdown(rows))
        return int(any(not LOW <= r.get("ratio", 0) <= HIGH for r in rows))
    print(f"CPU: {cpu_name()}, {os.cpu_count()} cores")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes:
            rows += bench_size(size, N_OF_SIZE[size], Path(tmp), args.limit_gb, args.methods)
    if not args.no_save:
        rows = save(rows)
    if args.markdown:
        print(markdown(rows))
    bad = [r for r in rows if "ratio" not in r or not LOW <= r["ratio"] <= HIGH]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
