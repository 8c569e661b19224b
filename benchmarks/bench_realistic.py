"""The models a real user would try, compared on the bundled realistic example (pr2-mocap).

    python benchmarks/bench_realistic.py [--exact never] [--variants ...] [--new-days 1]

The bundled ``pr2-mocap`` dataset (bayesarm.datasets.recipes.write_pr2_mocap: a PR2 measured by
motion capture on three days with an unknown marker body, gravity compliance, backlash,
re-homing and a moved capture system; days 1 and 2 calibrate, day 3 is held out) calibrated
under each model variant: geometric only (one marker, no compliance, no sessions), + compliance,
+ sessions, + the other markers of the body, and the full model with the marker's point given
(its true point, tool_sd_mm 0.05) instead of unknown. Per variant: the free set's size, the
parameters, FSBM's PSIS k-hat (and NUTS with ``--exact auto``), and every belief's RMS (3-D, mm)
and +-2 sd coverage (per coordinate) on the calibration days and on day 3, with the seconds it
took. One-marker variants keep marker A's rows only. ``--new-days N`` judges on N new days
(day3, day4, ...: write_pr2_mocap's ``new_days``) instead of day 3 alone: one held-out day is one
draw of a day's effects, and so is the coverage measured on it. Writes
benchmarks/results/NAME.json (``--name``, default bench_realistic).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from bayesarm import load_dataset
from bayesarm.datasets.recipes import pr2_mocap_variant
from common import point_figures, timed_calibration, write_result

#: name: (all markers, compliance, sessions, marker given)
VARIANTS = {
    "geometric": (False, False, False, False),
    "+ compliance": (False, True, False, False),
    "+ sessions": (False, True, True, False),
    "+ markers": (True, True, True, False),
    "markers only": (True, False, False, False),
    "full, marker given": (True, True, True, True),
}


def run(name: str, exact: str, new_days: int = 1) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        ds, rec, seconds = timed_calibration(
            lambda: load_dataset(pr2_mocap_variant(Path(tmp) / "data", *VARIANTS[name], new_days)),
            exact,
        )
        figures = {s: point_figures(rec, s) for s in ("calibration", "verification")}
        beliefs = {b: {s: figures[s][b] for s in figures} for b in figures["verification"]}
        return {
            "variant": name,
            "new_days": new_days,
            "num_free": len(ds.arm.free),
            "num_params": rec.model.num_params,
            "num_calibration_rows": ds.point_data("calibration").num_points,
            "recommendation": rec.recommendation,
            "beliefs": beliefs,
            "warnings": list(rec.warnings),
            "seconds": seconds,
        }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--exact", choices=("auto", "always", "never"), default="never")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--new-days", type=int, default=1)
    parser.add_argument("--name", default="bench_realistic")
    args = parser.parse_args()
    runs = []
    for name in args.variants:
        runs.append(run(name, args.exact, args.new_days))
        r, fs = runs[-1], runs[-1]["beliefs"]["fsbm"]
        print(f"{name:20s} params {r['num_params']:3d}  FSBM cal {fs['calibration']['rms_mm']:.3f} "
              f"mm {100 * fs['calibration']['coverage']:.1f} %, day3 "
              f"{fs['verification']['rms_mm']:.3f} mm {100 * fs['verification']['coverage']:.1f} %"
              f"  regression day3 {r['beliefs'].get('regression', {}).get('verification', {})}"
              f"  k-hat {r['recommendation']['checks']['psis_khat']}  {r['seconds']}")  # fmt: skip
    print(f"wrote {write_result(args.name, {'exact': args.exact, 'runs': runs})}")


if __name__ == "__main__":
    main()
