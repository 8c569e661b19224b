"""Loading big datasets: time and memory of ``load_dataset`` against the number of CSV rows.

For 10^4, 10^5 and 10^6 rows of (a) artifact readings (the paper's arm and artifact, 6 holes per
configuration: 15 lengths per 6 rows, so 2.5 x 10^6 lengths at 10^6 rows; random readings, since
loading does not solve anything) and (b) tracker points (the six-joint arm, probe positions from
its nominal FK plus 20 um noise), each load runs in a fresh subprocess and records:
- wall time of ``load_dataset`` (every check of issue 15 included: types, units, duplicates,
  holes, the scale check against the nominal arm, the prior), and of ``numpy.loadtxt`` of the
  same CSV in the same process (a parser that checks nothing: the baseline of the ratio);
- peak resident memory during the load beyond the process's before it (Linux: VmHWM after
  resetting it through /proc/self/clear_refs), and what stays resident with the Dataset, per row.
The figures to read: seconds at 10^6 rows, the slope of log time on log rows (1 = linear), the
ratio to loadtxt, and the memory per row staying flat.

Run: python benchmarks/bench_loading.py [--sizes 10000,100000,1000000]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from common import write_result

_CHILD = """
import json, sys, time
import numpy as np
from bayesarm import load_dataset
def status(key):  # kB, from /proc/self/status (Linux)
    for line in open("/proc/self/status"):
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024
folder, csv_name = sys.argv[1], sys.argv[2]
load_dataset()  # warm: imports, JAX's first calls
open("/proc/self/clear_refs", "w").write("5")  # peak RSS := current RSS
base = status("VmRSS")
t = time.perf_counter(); ds = load_dataset(folder); load = time.perf_counter() - t
peak, kept = status("VmHWM"), status("VmRSS")
t = time.perf_counter(); np.loadtxt(f"{folder}/{csv_name}", delimiter=",", skiprows=1)
loadtxt = time.perf_counter() - t
print(json.dumps({"load_seconds": load, "loadtxt_seconds": loadtxt, "peak_mb": peak - base,
                  "kept_mb": kept - base}))
"""


def _write_readings(folder: Path, rows: int, rng) -> str:
    from bayesarm.datasets import PAPER_DATASET

    shutil.copytree(PAPER_DATASET, folder)
    config = np.arange(rows) // 6 + 1
    hole = np.arange(rows) % 6 + 1
    q = rng.uniform(-1.0, 1.0, (rows, 3)) * [180.0, 90.0, 90.0]  # degrees, as the paper's
    table = np.column_stack([config, hole, q])
    np.savetxt(
        folder / "readings.csv",
        table,
        delimiter=",",
        fmt=["%d", "%d", "%.6f", "%.6f", "%.6f"],
        header="configuration,hole,q1,q2,q3",
        comments="",
    )
    return "readings.csv"


def _write_points(folder: Path, rows: int, rng) -> str:
    from bayesarm.datasets import BUNDLED, load_dataset

    shutil.copytree(BUNDLED["six-dof-tracker"], folder)
    arm = load_dataset(folder).arm
    q = rng.uniform(-np.pi, np.pi, (rows, arm.num_joints))
    xyz = np.asarray(arm.positions(np.zeros(arm.num_free), q)) + 20e-6 * rng.normal(size=(rows, 3))
    table = np.column_stack([np.arange(1, rows + 1), xyz * 1e3, np.rad2deg(q)])
    header = "point,x,y,z," + ",".join(arm.joint_names)
    fmt = ["%d", *["%.6f"] * 3, *["%.6f"] * arm.num_joints]
    np.savetxt(folder / "points.csv", table, delimiter=",", fmt=fmt, header=header, comments="")
    toml = (folder / "dataset.toml").read_text()
    last = rows
    toml = toml[: toml.index("verification_points")] + f"verification_points = [{last}]\n"
    (folder / "dataset.toml").write_text(toml)
    return "points.csv"


def _measure(folder: Path, csv_name: str) -> dict:
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(folder), csv_name],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="10000,100000,1000000")
    args = parser.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    rng = np.random.default_rng(0)
    result = {}
    for kind, writer in (("readings", _write_readings), ("points", _write_points)):
        rows = []
        for n in sizes:
            with tempfile.TemporaryDirectory() as tmp:
                folder = Path(tmp) / "ds"
                csv_name = writer(folder, n, rng)
                size_mb = (folder / csv_name).stat().st_size / 2**20
                row = {"rows": n, "csv_mb": size_mb, **_measure(folder, csv_name)}
            row["ratio_to_loadtxt"] = row["load_seconds"] / row["loadtxt_seconds"]
            row["peak_bytes_per_row"] = row["peak_mb"] * 2**20 / n
            row["kept_bytes_per_row"] = row["kept_mb"] * 2**20 / n
            print(
                f"{kind:8s} {n:>8d} rows ({size_mb:6.1f} MB): load {row['load_seconds']:6.2f} s "
                f"({row['ratio_to_loadtxt']:.2f}x loadtxt), peak +{row['peak_mb']:.0f} MB "
                f"({row['peak_bytes_per_row']:.0f} B/row; kept {row['kept_bytes_per_row']:.0f})",
                flush=True,
            )
            rows.append(row)
        slope = np.polyfit(
            np.log([r["rows"] for r in rows]), np.log([r["load_seconds"] for r in rows]), 1
        )[0]
        result[kind] = {"rows": rows, "time_slope_log_log": float(slope)}
        print(f"{kind}: slope of log time on log rows {slope:.3f}")
    print(f"wrote {write_result('bench_loading', result)}")


if __name__ == "__main__":
    main()
