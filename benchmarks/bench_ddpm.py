"""The DDPM against the exact solver: field error on held-out sources and on the held-out layout,
table build time for all candidates, a figure, and (from a gsl-bench CSV with both plume models)
the localization table. Prints markdown for docs/plume-model.md.

    .venv/bin/python benchmarks/bench_ddpm.py --figure docs/img/ddpm_vs_exact.png \\
        --results out/ddpm-eval/results.csv
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from collections import defaultdict

import numpy as np
from scipy.stats import spearmanr

from knowledge.build import belief_grid
from knowledge.ddpm import DEFAULT_CHECKPOINT, encode_layout, load_checkpoint, predict_log, table_from_log
from knowledge.mixing import matched_diffusivity_m2ps
from knowledge.plume import PlumeModel, PlumeParams
from tools.mission import assumed_mixing
from tools.plume_dataset import TEST, TRAIN, VAL, build_dataset
from world.maps import builtin_map_names, resolve_map
from world.physics import world_params
from world.wind import load_wind


def _encoding(ckpt, spec):
    """The checkpoint's inputs for ``spec`` (with its wind when the model reads the wind)."""
    return encode_layout(spec, ckpt.config, load_wind(spec) if ckpt.config.wind_channels else None)


def peak_offset_m(fields: np.ndarray, sources_xy: np.ndarray, cell_m: float) -> np.ndarray:
    """(N,) distance from each field's maximum (cell centre) to its source, m."""
    n, ny, nx = fields.shape
    j, i = np.unravel_index(fields.reshape(n, -1).argmax(axis=1), (ny, nx))
    return np.hypot((i + 0.5) * cell_m - sources_xy[:, 0], (j + 0.5) * cell_m - sources_xy[:, 1])


def field_errors(ckpt, net, layout, split: int) -> dict:
    """Log10 MAE over fluid cells and the per-source Spearman ρ of t (exact vs DDPM), and how far
    each field's maximum lies from its source."""
    sel = np.flatnonzero(layout.split == split)
    if len(sel) == 0:
        return {}
    enc = _encoding(ckpt, layout.spec)
    pred = predict_log(net, enc, layout.sources_xy[sel], ckpt.config)
    true = layout.targets[sel]
    fluid = ~enc.solid
    err = np.abs(pred - true)[:, fluid]
    rhos = [spearmanr(true[k][fluid], pred[k][fluid]).statistic for k in range(len(sel))]
    xs = (np.arange(enc.shape[1]) + 0.5) * enc.cell_size_m
    ys = (np.arange(enc.shape[0]) + 0.5) * enc.cell_size_m
    src = layout.sources_xy[sel]
    near = (
        np.hypot(xs[None, None, :] - src[:, 0, None, None], ys[None, :, None] - src[:, 1, None, None]) <= 1.0
    ) & fluid
    mae_near = float(np.abs(pred - true)[near].mean())
    above = true[:, fluid] > ckpt.config.log_floor + 1e-6
    # how well the table's exact zeros match: exact floored cells the DDPM also zeroes, and
    # exact positive cells it keeps
    rel = pred[:, fluid] - pred[:, fluid].max(axis=1, keepdims=True)
    zero = rel < ckpt.config.zero_below_log10
    return {
        "n": len(sel),
        "mae": float(err.mean()),
        "mae_above_floor": float(err[above].mean()),
        "mae_near": mae_near,
        "peak_offset": float(np.mean(peak_offset_m(pred, src, enc.cell_size_m))),
        "peak_offset_exact": float(np.mean(peak_offset_m(true, src, enc.cell_size_m))),
        "rho_median": float(np.median(rhos)),
        "rho_mean": float(np.mean(rhos)),
        "zero_agree": float((zero == ~above).mean()),
        "pred": pred,
        "true": true,
        "sel": sel,
    }


def timing(ckpt, name: str) -> tuple[float, float, int]:
    """(exact s, ddpm s, N_e) to build the whole table of a built-in map from nothing (wind cached)."""
    import torch

    spec = resolve_map(name)
    wind = load_wind(spec)
    cands = belief_grid(spec, 0.2).centers_m()
    t0 = time.perf_counter()
    params = PlumeParams()
    k = matched_diffusivity_m2ps(wind, assumed_mixing(world_params(spec).gas), params)
    PlumeModel(wind, params, diffusivity_m2ps=k).table(cands)
    t1 = time.perf_counter()
    torch.set_num_threads(1)
    enc = encode_layout(spec, ckpt.config, wind if ckpt.config.wind_channels else None)
    table_from_log(predict_log(ckpt.network(), enc, cands, ckpt.config), enc, ckpt.config)
    t2 = time.perf_counter()
    return t1 - t0, t2 - t1, len(cands)


def figure(ckpt, ds, results: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = []
    for lay in ds.layouts:
        if lay.role == "builtin" or lay.role == "test":
            r = results[(lay.spec.name, VAL if lay.role == "builtin" else TEST)]
            k = int(
                np.argsort(
                    [
                        abs(x - r["rho_median"])
                        for x in [
                            spearmanr(
                                r["true"][i][~encode_layout(lay.spec).solid],
                                r["pred"][i][~encode_layout(lay.spec).solid],
                            ).statistic
                            for i in range(len(r["sel"]))
                        ]
                    ]
                )[0]
            )
            rows.append((lay, r, k))
    fig, axes = plt.subplots(len(rows), 2, figsize=(11, 2.3 * len(rows)), squeeze=False)
    for (lay, r, k), ax in zip(rows, axes):
        enc = encode_layout(lay.spec)
        src = lay.sources_xy[r["sel"][k]]
        for a, field, title in ((ax[0], r["true"][k], "exact"), (ax[1], r["pred"][k], "DDPM")):
            shown = np.ma.masked_array(field, enc.solid)
            im = a.imshow(
                shown,
                origin="lower",
                extent=(0, lay.spec.width_m, 0, lay.spec.height_m),
                vmin=-6,
                vmax=0,
                cmap="viridis",
            )
            a.plot(*src, "r+", ms=10, mew=2)
            a.set_title(
                f"{lay.spec.name} ({'held-out layout' if lay.role == 'test' else 'held-out source'}): {title}",
                fontsize=9,
            )
            a.set_xticks([])
            a.set_yticks([])
    fig.colorbar(im, ax=axes, shrink=0.6, label="log10 c / c_max")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    print(f"figure: {path}", file=sys.stderr)


def localization(path: str, exact_path: str | None) -> None:
    """Paired table from gsl-bench rows (belief sharing, uncalibrated, 3 robots); exact-model rows
    missing from ``path`` are taken from ``exact_path`` (the committed benchmark, bit-identical
    for the same code and seeds)."""

    def ok(r):
        return (
            r["status"] == "ok"
            and r["method"] == "belief-sharing"
            and r["sensors"] == "uncalibrated"
            and r["robots"] == "3"
            and not r.get("tag")
            and r.get("overrides", "{}") in ("", "{}")
        )

    rows = [r for r in csv.DictReader(open(path, newline="")) if ok(r)]
    if exact_path:
        rows = [r for r in csv.DictReader(open(exact_path, newline="")) if ok(r)] + rows
    cells: dict = defaultdict(dict)
    for r in rows:  # later rows (this run's) win
        cells[(r["map"], r.get("plume") or "exact")][int(r["seed"])] = (
            r["success"] == "True",
            float(r["error_m"]),
            float(r["t_sim_s"]),
        )
    maps = sorted({m for m, _ in cells})
    print(
        "\n| map | exact success | ddpm success | exact median error m | ddpm median error m | "
        "seeds both succeed / only exact / only ddpm |"
    )
    print("|---|---|---|---|---|---|")
    tot = defaultdict(int)
    for m in maps + ["all"]:
        if m == "all":
            e, d = {}, {}
            for mm in maps:
                e.update({(mm, s): v for s, v in cells[(mm, "exact")].items()})
                d.update({(mm, s): v for s, v in cells[(mm, "ddpm")].items()})
        else:
            e, d = cells[(m, "exact")], cells[(m, "ddpm")]
        seeds = sorted(set(e) & set(d))
        if not seeds:
            continue
        es = sum(e[s][0] for s in seeds)
        ds_ = sum(d[s][0] for s in seeds)
        both = sum(e[s][0] and d[s][0] for s in seeds)
        print(
            f"| {m} | {es}/{len(seeds)} ({100 * es / len(seeds):.0f} %) | {ds_}/{len(seeds)} "
            f"({100 * ds_ / len(seeds):.0f} %) | {np.median([e[s][1] for s in seeds]):.2f} | "
            f"{np.median([d[s][1] for s in seeds]):.2f} | {both} / {es - both} / {ds_ - both} |"
        )
        tot[m] = len(seeds)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT))
    parser.add_argument("--figure", default=None)
    parser.add_argument("--results", default=None, help="gsl-bench CSV with rows of both plume models")
    parser.add_argument(
        "--exact-results",
        default="docs/results/history/results-seeds0-29.csv",
        help="exact-model rows for seeds the --results file lacks ('' for none)",
    )
    parser.add_argument("--no-timing", action="store_true")
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    ckpt = load_checkpoint(args.checkpoint)
    net = ckpt.network()
    ds = build_dataset(progress=False)
    if ds.data_hash != ckpt.data_hash:
        print(
            f"warning: checkpoint was trained on data {ckpt.data_hash[:16]}, dataset is {ds.data_hash[:16]}",
            file=sys.stderr,
        )
    members = ckpt.training.get("members", [ckpt.training])
    print(f"checkpoint {args.checkpoint}: {len(members)} network(s)")
    for tr in members:
        stages = tr.get("stages", [tr])
        walls = ", ".join(f"{st['wall_s']:.0f}" for st in stages)
        print(
            f"- {len(stages)} stages ({walls} s); last stage: "
            f"best epoch {tr['best_epoch']}, val mse {tr['best_val_mse']:.4f} (its own loss), "
            f"{sum(st['wall_s'] for st in stages):.0f} s in all, {tr['n_parameters']} parameters, "
            f"{tr['train_sources']} train / {tr['val_sources']} val sources"
        )
    print()
    print(
        "| layout | role | sources | log10 MAE (fluid cells) | MAE where exact > floor | MAE within 1 m of the source | "
        "Spearman ρ median (mean) | zero/non-zero agreement | field maximum to source, m (exact) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    results = {}
    pooled = defaultdict(list)
    for lay in ds.layouts:
        split = TEST if lay.role == "test" else VAL
        r = field_errors(ckpt, net, lay, split)
        results[(lay.spec.name, split)] = r
        group = {
            "builtin": "built-in maps, held-out sources",
            "random": "random layouts, held-out sources",
            "test": "held-out layout",
        }[lay.role]
        pooled[group].append(r)
        print(
            f"| {lay.spec.name} | {group} | {r['n']} | {r['mae']:.3f} | {r['mae_above_floor']:.3f} | {r['mae_near']:.3f} | "
            f"{r['rho_median']:.3f} ({r['rho_mean']:.3f}) | {r['zero_agree']:.3f} | "
            f"{r['peak_offset']:.2f} ({r['peak_offset_exact']:.2f}) |"
        )
    for group, rs in pooled.items():
        n = sum(r["n"] for r in rs)
        w = lambda key: sum(r[key] * r["n"] for r in rs) / n  # noqa: E731
        print(
            f"| **all** | {group} | {n} | {w('mae'):.3f} | {w('mae_above_floor'):.3f} | {w('mae_near'):.3f} | "
            f"– ({w('rho_mean'):.3f}) | {w('zero_agree'):.3f} | {w('peak_offset'):.2f} ({w('peak_offset_exact'):.2f}) |"
        )
    train_r = field_errors(ckpt, net, ds.layouts[0], TRAIN)
    print(
        f"\n(for comparison, training sources of {ds.layouts[0].spec.name}: MAE {train_r['mae']:.3f}, "
        f"ρ median {train_r['rho_median']:.3f})"
    )
    if args.figure:
        figure(ckpt, ds, results, args.figure)
    if not args.no_timing:
        print("\n| map | N_e | exact table s | DDPM table s (1 thread) |\n|---|---|---|---|")
        for name in builtin_map_names():
            te, td, n = timing(ckpt, name)
            print(f"| {name} | {n} | {te:.2f} | {td:.2f} |")
    if args.results:
        localization(args.results, args.exact_results or None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
