"""Trainer subcommands of the cost pipeline: ``collect``, ``fit-analytical``, ``predictors``, ``datasheet``.

Wire into the trainer CLI with ``register(subparsers)`` and ``if dispatch(args): return 0``; standalone:
``python -m s3d_trainer.costs.cli collect --world block`` etc. Every command records what it made in
``models/manifest.json`` (other keys are kept) unless ``--no-manifest``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import shlex
import sys
from pathlib import Path
from typing import Any

from s3d_shared.capability import REPO_ROOT, load_capability, models_dir

from .policy_id import default_policy_path, policy_identity

COMMANDS = ("collect", "fit-analytical", "predictors", "datasheet", "calibrate")


def _now() -> str:
    return dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _rel(p: Path) -> str:
    """A manifest path: under the models folder as ``models/...`` (whichever folder ``S3D_MODELS_DIR`` names, so a
    chain built in a copy records the paths it will have once swapped in), else relative to the repository."""
    q = Path(p).resolve()
    try:
        return str(Path("models") / q.relative_to(models_dir().resolve()))
    except ValueError:
        pass
    try:
        return str(q.relative_to(REPO_ROOT))
    except ValueError:
        return str(p)


def update_manifest(key: str, entry: dict[str, Any], path: Path | None = None) -> Path:
    """Set ``manifest[key] = entry`` in ``models/manifest.json`` (created if absent; other keys kept)."""
    p = path or (models_dir() / "manifest.json")
    man: dict[str, Any] = json.loads(p.read_text()) if p.is_file() else {}
    man[key] = {**entry, "updated_utc": _now()}
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(man, indent=2, sort_keys=True) + "\n")
    return p


def _policy_arg(value: str | None) -> str | None:
    """``--policy``: a path, ``zero``, or default (models/policy/policy.npz, else the zero policy)."""
    if value is None:
        p = default_policy_path()
        return None if p is None else str(p)
    return None if value == "zero" else value


def _require_heading(value: str, policy_path: str | None) -> bool:
    if value in ("yes", "no"):
        return value == "yes"
    if policy_path is None:
        return False
    from s3d_shared.policy import MLPPolicy

    stage = MLPPolicy.load(policy_path).meta.get("stage")
    return stage is not None and int(stage) >= 4


def _sizes(args: argparse.Namespace, cap: Any) -> dict[str, list[float]]:
    from .worlds import WORLD_KINDS, obstacle_sizes

    top = None if args.sizes == "capability" else ("thesis" if args.sizes == "thesis" else float(args.sizes))
    return {k: obstacle_sizes(k, cap, n=args.n_sizes, top=top) for k in WORLD_KINDS}


def register(sub: argparse._SubParsersAction) -> None:
    """Add the cost subcommands to a subparsers object."""
    c = sub.add_parser("collect", help="cost dataset of the policy on a static block/gap/hurdle world")
    c.add_argument("--world", required=True, choices=["block", "gap", "hurdle", "all", "courses"],
                   help="an obstacle world, all three, or 'courses': roadmap tasks on the maps of --courses-dir")
    c.add_argument("--courses-dir", default=None, help="course JSON folder for --world courses "
                   "(bench/courses/generate.py --out DIR); --layouts courses, --tasks-per-arena tasks each")
    c.add_argument("--out", default=None, help="dataset root (default models/datasets/costs)")
    c.add_argument("--policy", default=None, help="policy .npz or 'zero' (default models/policy/policy.npz)")
    c.add_argument("--layouts", type=int, default=5, help="world layouts (split unit: last=test, next=val)")
    c.add_argument("--tasks-per-arena", type=int, default=10)
    c.add_argument("--trials", type=int, default=10, help="robots per task")
    c.add_argument("--workers", type=int, default=1, help="parallel processes (the machine is shared: default 1)")
    c.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run the shards as tasks on a Ray cluster (auto, ray://host:10001, or local: a private "
                        "instance of --workers CPUs); default $S3D_RAY_ADDRESS, else local processes")
    c.add_argument("--max-minutes", type=float, default=None, help="stop cleanly after this long (resumable)")
    c.add_argument("--shard-size", type=int, default=10)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--require-heading", choices=["auto", "yes", "no"], default="auto",
                   help="the ±5° heading rule at waypoints (auto: yes for a stage-4 policy)")
    c.add_argument("--sizes", default="capability", help="obstacle size range: 'capability' (the spec's limits and "
                   "a bit beyond), 'thesis' (blocks/hurdles to 1.0 m, gaps to 1.2 m) or a top size in metres")
    c.add_argument("--n-sizes", type=int, default=8, help="obstacle sizes per world (plus a flat arena)")
    c.add_argument("--overwrite", action="store_true", help="discard shards made with another policy/config")
    c.add_argument("--no-manifest", action="store_true")
    f = sub.add_parser("fit-analytical", help="controlled 3-waypoint experiments -> models/analytical.json")
    f.add_argument("--policy", default=None)
    f.add_argument("--out", default=None, help="default models/analytical.json")
    f.add_argument("--data-dir", default=None, help="experiments + PNGs (default models/datasets/analytical)")
    f.add_argument("--trials", type=int, default=10)
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--require-heading", choices=["auto", "yes", "no"], default="auto")
    f.add_argument("--sizes", default="capability", help="obstacle size range: 'capability' (the spec's limits and "
                   "a bit beyond), 'thesis' (blocks/hurdles to 1.0 m, gaps to 1.2 m) or a top size in metres")
    f.add_argument("--n-sizes", type=int, default=8, help="obstacle sizes per world (plus a flat arena)")
    f.add_argument("--no-manifest", action="store_true")
    p = sub.add_parser("predictors", help="train the CNN+MLP energy/time/success predictors -> models/predictors/")
    p.add_argument("--data", "--datasets", nargs="+", default=None, dest="data",
                   help="dataset roots, trained on their union (default models/datasets/costs)")
    p.add_argument("--out", default=None, help="default models/predictors")
    p.add_argument("--no-calibrate", action="store_true", help="skip refitting success_calibration.json")
    p.add_argument("--minutes", type=float, default=3.0, help="training budget for the three nets together")
    p.add_argument("--max-epochs", type=int, default=1000)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--patience", type=int, default=150, help="epochs without a better validation loss")
    p.add_argument("--min-attempts", type=int, default=3, help="robots that must have started the edge")
    p.add_argument("--analytical", default=None, help="analytical.json whose per-metre terms cap the lower bounds")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-manifest", action="store_true")
    k = sub.add_parser("calibrate", help="fit the success calibration (validation layouts) and report it (test "
                       "layouts) -> models/predictors/success_calibration.json, calibration.md, PNG")
    k.add_argument("--data", "--datasets", nargs="+", default=None, dest="data",
                   help="dataset roots (default models/datasets/costs)")
    k.add_argument("--predictors", default=None, help="predictors folder (default models/predictors)")
    k.add_argument("--method", choices=["auto", "isotonic", "platt"], default="auto")
    k.add_argument("--no-manifest", action="store_true")
    d = sub.add_parser("datasheet", help="(re)write DATASHEET.md + PNGs of the cost datasets")
    d.add_argument("--data", default=None)
    d.add_argument("--no-manifest", action="store_true")


def _command(args: argparse.Namespace) -> str:
    return "python -m s3d_trainer " + " ".join(shlex.quote(a) for a in getattr(args, "_argv", sys.argv[1:]))


def _datasets_entry(root: Path, command: str) -> dict[str, Any]:
    from .datasheet import dataset_summary

    summ = dataset_summary(root)
    return {"what": "cost datasets (thesis 4.0.2): block/gap/hurdle worlds, 10 robots per task",
            "path": _rel(root), "datasheet": _rel(root / "DATASHEET.md"), "command": command,
            "policy": sorted({str(s.get("policy")) for s in summ.values()}),
            "metrics": {w: {k: s.get(k) for k in ("samples", "samples_success_ge_0.5", "mean_success_rate",
                                                   "collection_wall_s", "layouts")} for w, s in summ.items()}}


def dispatch(args: argparse.Namespace) -> bool:
    """Run the cost subcommand in ``args.cmd``; False when it is not one of ours."""
    cmd = getattr(args, "cmd", None)
    if cmd not in COMMANDS:
        return False
    command = _command(args)
    if cmd == "collect":
        from .collect import CollectConfig, collect
        from .datasheet import write_datasheet

        pol = _policy_arg(args.policy)
        rh = _require_heading(args.require_heading, pol)
        root = Path(args.out) if args.out else models_dir() / "datasets" / "costs"
        from s3d_trainer.fanout import ray_address

        worlds = ["block", "gap", "hurdle"] if args.world == "all" else [args.world]
        cap = load_capability()
        minutes = args.max_minutes
        import time

        t_end = None if minutes is None else time.time() + 60 * minutes
        for w in worlds:
            left = None if t_end is None else max(0.0, (t_end - time.time()) / 60)
            if t_end is not None and args.world == "all":  # share the budget over the remaining worlds
                left = left / (len(worlds) - worlds.index(w))
            cfg = CollectConfig(world=w, sizes=_sizes(args, cap)[w] if w != "courses" else None,
                                layouts=args.layouts, tasks_per_arena=args.tasks_per_arena,
                                courses_dir=args.courses_dir, trials=args.trials, seed=args.seed,
                                require_heading=rh, shard_size=args.shard_size)
            res = collect(cfg, root, pol, workers=args.workers, max_minutes=left, cap=cap, command=command,
                          overwrite=args.overwrite, ray=ray_address(args.ray))
            print(json.dumps(res))
        md = write_datasheet(root)
        print(f"datasheet: {md}")
        if not args.no_manifest:
            update_manifest("cost_datasets", _datasets_entry(root, command))
    elif cmd == "datasheet":
        from .datasheet import write_datasheet

        root = Path(args.data) if args.data else models_dir() / "datasets" / "costs"
        print(write_datasheet(root))
        if not args.no_manifest:
            update_manifest("cost_datasets", _datasets_entry(root, command))
    elif cmd == "fit-analytical":
        from .fit_analytical import fit_analytical

        pol = _policy_arg(args.policy)
        out = Path(args.out) if args.out else models_dir() / "analytical.json"
        data_dir = Path(args.data_dir) if args.data_dir else models_dir() / "datasets" / "analytical"
        res = fit_analytical(pol, out, data_dir, trials=args.trials, seed=args.seed, command=command,
                             require_heading=_require_heading(args.require_heading, pol),
                             sizes=_sizes(args, load_capability()))
        print(json.dumps({k: res[k] for k in ("path", "policy", "wall_s", "provisional")}))
        m = res["metrics"]
        print(json.dumps({k: m.get(k) for k in ("energy_j", "time_s", "successful_trials", "trials")}))
        if not args.no_manifest:
            update_manifest("analytical", {
                "what": "analytical edge costs (thesis 4.0.1): NNLS polynomial energy/time fits + logistic success",
                "path": _rel(out), "schema": "s3d.analytical/1", "command": command,
                "policy": policy_identity(pol), "provisional": res["provisional"],
                "data": _rel(data_dir), "metrics": {k: m.get(k) for k in ("energy_j", "time_s", "trials",
                                                                           "successful_trials", "experiment_wall_s")}})
    elif cmd == "predictors":
        from .collect import load_datasets
        from .predictors import train_predictors

        roots = [Path(r) for r in args.data] if args.data else [models_dir() / "datasets" / "costs"]
        root = roots[0]
        out = Path(args.out) if args.out else models_dir() / "predictors"
        data = load_datasets(roots)
        if not data:
            raise SystemExit(f"no dataset shards under {', '.join(map(str, roots))}: run collect first")
        apath = Path(args.analytical) if args.analytical else models_dir() / "analytical.json"
        alb = None
        if apath.is_file():
            spec = json.loads(apath.read_text())
            if not spec.get("provisional", True):
                alb = {"energy_j": float(spec["energy_j"]["coef"]["d"]), "time_s": float(spec["time_s"]["coef"]["d"])}
        metas = [json.loads(f.read_text()) for r in roots for f in sorted(r.glob("*/meta.json"))]
        pids = sorted({m.get("policy") for m in metas})
        cfg = train_predictors(data, out, minutes=args.minutes, analytical_lb=alb, policy_id=",".join(pids),
                               source=command, min_attempts=args.min_attempts, seed=args.seed, threads=args.threads,
                               max_epochs=args.max_epochs, lr=args.lr, patience=args.patience)
        print(json.dumps({k: cfg["outputs"][k].get("metrics", {}).get("test", cfg["outputs"][k].get("metrics"))
                          for k in cfg["outputs"]}, indent=1))
        if not args.no_manifest:
            update_manifest("predictors", {
                "what": "CNN+MLP edge-cost predictors (thesis 3.2.2): energy/time regressors, success classifier",
                "path": _rel(out), "schema": "s3d.predictors/1", "command": command,
                "policy": metas[0].get("policy_info") if len(metas) else None, "dataset": _rel(root),
                "provisional": cfg["provisional"],
                "lower_bounds": {k: cfg["outputs"][k].get("lb_per_m") for k in ("energy_j", "time_s")},
                "metrics": {k: cfg["outputs"][k].get("metrics") for k in cfg["outputs"]}})
        if not args.no_calibrate:
            _calibrate(data, out, "auto", command + " (its calibration step)", args.no_manifest, roots)
    elif cmd == "calibrate":
        from .collect import load_datasets

        roots = [Path(r) for r in args.data] if args.data else [models_dir() / "datasets" / "costs"]
        data = load_datasets(roots)
        if not data:
            raise SystemExit(f"no dataset shards under {', '.join(map(str, roots))}: run collect first")
        pdir = Path(args.predictors) if args.predictors else models_dir() / "predictors"
        _calibrate(data, pdir, args.method, command, args.no_manifest, roots)
    return True


def _calibrate(data: dict[str, Any], pdir: Path, method: str, command: str, no_manifest: bool,
               roots: list[Path]) -> None:
    from .calibrate import run_calibrate

    try:
        rep = run_calibrate(data, pdir, method=method, command=command)
    except ValueError as exc:  # too few layouts for a calibration and a test split
        print(f"calibrate: skipped ({exc})")
        return
    print(json.dumps({k: {s: {m: v[s].get(m) for m in ("ece", "brier")} for s in ("before", "after")}
                      for k, v in rep["per_kind"].items()}, indent=1))
    if not no_manifest:
        update_manifest("success_calibration", {
            "what": "per-edge success calibration of the predictors (issue 15): fit on validation layouts",
            "path": _rel(pdir / "success_calibration.json"), "schema": "s3d.calibration/1", "command": command,
            "report": _rel(pdir / "calibration.md"), "datasets": [_rel(r) for r in roots], "method": rep["method"],
            "metrics": {k: {s: {m: v[s].get(m) for m in ("ece", "brier", "roc_auc")} for s in ("before", "after")}
                        for k, v in rep["per_kind"].items()}})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m s3d_trainer.costs.cli")
    sub = ap.add_subparsers(dest="cmd", required=True)
    register(sub)
    argv = sys.argv[1:] if argv is None else argv
    args = ap.parse_args(argv)
    args._argv = argv
    dispatch(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
