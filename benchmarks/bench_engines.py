"""Every approximation against NUTS, with its cost: FSBM, Laplace at the mode, SVI (full-rank
Gaussian), Pathfinder (BlackJAX's, its best Gaussian), a normalising flow (SVI of an inverse
autoregressive flow: draws), on bundled datasets, in one run
(``bayesarm.compare(..., engines=...)``).

Per dataset and engine: the largest |z| of the means and the range of the sd ratios against NUTS
(4 chains x (1000 + 1000) by default), W2 and KL, PSIS k-hat, coverage of the calibration and
verification values at +-2 sd, and the engine's wall seconds (compilation included; FSBM's is
the whole calibration, NUTS's its first run's sampling). Printed, and written to
benchmarks/results/bench_engines.json with the date and machine.

With ``--figure``, also benchmarks/results/bench_engines.png: each engine's W2 from NUTS (its
accuracy) against its seconds, one panel per dataset; ``--figure-only`` draws it from the
results file without running anything.

With ``--merge``, the datasets run replace theirs in the existing results file (same NUTS
options and expansion) and the others are kept; ``measured`` gives each dataset's date.

Run: python benchmarks/bench_engines.py [--datasets paper,six-dof-tracker] [--quick] [--figure]
     [--merge]
"""

from __future__ import annotations

import argparse
import datetime
import json

import bayesarm
from bayesarm.measurements.dataset import SPLITS
from common import RESULTS, write_result

DATASETS = ("paper", "six-dof", "six-dof-tracker", "six-dof-mixed", "ur5e-tracker", "pr2-mocap")


def _row(comp, name: str) -> dict:
    entry = comp.engines[name]
    if "error" in entry:
        return {"error": entry["error"], "seconds": entry["seconds"]}
    m = entry["metrics"]
    coverage = {
        kind: {s: comp.predictions[name][kind][s].coverage() for s in SPLITS}
        for kind in comp.calibration.model.keys
    }
    return {
        "max_abs_z": float(max(abs(v) for v in m["z_error"].values())),
        "sd_ratio": [float(min(m["sd_ratio"].values())), float(max(m["sd_ratio"].values()))],
        "w2": m["w2"],
        "kl": m["kl"],
        "psis_khat": m["psis_khat"],
        "coverage": coverage,
        "seconds": entry["seconds"],
        "z_error": m["z_error"],
        "sd_ratio_by_name": m["sd_ratio"],
    }


def _previous(nuts: dict, expansion: str) -> tuple[dict, dict]:
    """The results file's rows and dates where it was run with the same options, else none."""
    path = RESULTS / "bench_engines.json"
    if not path.exists():
        return {}, {}
    old = json.loads(path.read_text())
    if old.get("nuts") != nuts or old.get("expansion", "mle") != expansion:
        raise SystemExit(f"--merge: {path} was run with other NUTS options or expansion")
    return old["results"], old.get("measured", dict.fromkeys(old["results"], old["date"]))


def figure(path=RESULTS / "bench_engines.json"):
    """Accuracy (W2 from NUTS, in NUTS sds) against cost (seconds) per engine and dataset, the
    NUTS run's sampling seconds as a dashed line, written beside the results file."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    results = json.loads(path.read_text())["results"]
    fig, axes = plt.subplots(
        1, len(results), figsize=(4 * len(results), 3.4), layout="constrained", squeeze=False
    )
    for ax, (name, rows) in zip(axes[0], results.items(), strict=True):
        for engine, row in rows.items():
            if engine == "nuts" or "error" in row:
                continue
            ax.plot(row["seconds"], row["w2"], "o")
            ax.annotate(
                engine, (row["seconds"], row["w2"]), xytext=(4, 3), textcoords="offset points"
            )
        ax.axvline(rows["nuts"]["seconds"], color="0.5", lw=0.8, ls="--")
        ax.set_title(f"{name} (dashed: NUTS's sampling)")
        ax.set_xlabel("seconds (wall, compilation included)")
        ax.set_ylabel("W2 from NUTS (NUTS sds)")
        ax.set_ylim(bottom=0)
    out = path.with_suffix(".png")
    fig.savefig(out, dpi=90)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets", default=",".join(DATASETS))
    parser.add_argument("--quick", action="store_true", help="NUTS 2 x (300 + 300)")
    parser.add_argument("--figure", action="store_true", help="also write bench_engines.png")
    parser.add_argument("--figure-only", action="store_true", help="only draw the figure")
    parser.add_argument("--merge", action="store_true", help="keep the other datasets' results")
    parser.add_argument(
        "--expansion",
        default="mle",
        choices=("auto", "mle", "marginal"),
        help="FSBM's (default mle: the table in docs/compare.md, measured before auto was "
        "calibrate's default)",
    )
    args = parser.parse_args()
    if args.figure_only:
        print(f"written {figure()}")
        return
    nuts = (
        dict(num_chains=2, num_warmup=300, num_samples=300)
        if args.quick
        else dict(num_chains=4, num_warmup=1000, num_samples=1000)
    )
    results, measured = _previous(nuts, args.expansion) if args.merge else ({}, {})
    for name in args.datasets.split(","):
        comp = bayesarm.compare(
            bayesarm.load_dataset(name),
            engines=("fsbm", "laplace", "svi", "pathfinder", "flow"),
            expansion=args.expansion,
            **nuts,
        )
        rows = {e: _row(comp, e) for e in comp.engines}
        nuts_cov = {
            kind: {s: comp.predictions["nuts"][kind][s].coverage() for s in SPLITS}
            for kind in comp.calibration.model.keys
        }
        rows["nuts"] = {
            "seconds": comp.nuts.diagnostics["seconds"],
            "coverage": nuts_cov,
            "trustworthy": comp.diagnostics["trustworthy"],
            "floor_max_abs_z": float(max(abs(v) for v in comp.floor["z_error"].values())),
            "floor_sd_ratio": [
                float(min(comp.floor["sd_ratio"].values())),
                float(max(comp.floor["sd_ratio"].values())),
            ],
        }
        results[name] = rows
        measured[name] = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
        # written after every dataset: a long one interrupted leaves the others
        out = write_result(
            "bench_engines",
            {
                "nuts": nuts,
                "expansion": args.expansion,
                "results": results,
                "measured": measured,
                "engines": list(rows),
            },
        )
        for e, r in rows.items():
            if "error" in r:
                print(f"{name:16s} {e:10s} failed: {r['error']}")
            elif e == "nuts":
                print(
                    f"{name:16s} {e:10s} {r['seconds']:7.1f} s  trustworthy {r['trustworthy']}, "
                    f"floor |z| {r['floor_max_abs_z']:.2f}, sd ratio {r['floor_sd_ratio']}"
                )
            else:
                cov = "; ".join(
                    f"{k} {100 * c['calibration']:.1f}/{100 * c['verification']:.1f}"
                    for k, c in r["coverage"].items()
                )
                print(
                    f"{name:16s} {e:10s} {r['seconds']:7.1f} s  |z| {r['max_abs_z']:.2f}  sd "
                    f"{r['sd_ratio'][0]:.3f}-{r['sd_ratio'][1]:.3f}  W2 {r['w2']:.3f}  KL "
                    f"{r['kl']:.3f}  k-hat {r['psis_khat']:.2f}  {cov}"
                )
    print(f"written {out}")
    if args.figure:
        print(f"written {figure()}")


if __name__ == "__main__":
    main()
