"""CLI: ``python -m s3d_trainer policy --stage N [--resume] [--budget-minutes M]`` and ``eval-policy``."""

from __future__ import annotations

import argparse
import os
import sys

# Before numpy loads: multi-threaded BLAS on the policy's small matmuls made MLPPolicy.act ~20x slower whenever
# another process held the second core (measured 22 ms vs ~1 ms per call for 50 robots).
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m s3d_trainer")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("policy", help="train one stage of the locomotion policy")
    p.add_argument("--stage", type=int, required=True, choices=[1, 2, 3, 4, 5])
    p.add_argument("--resume", action="store_true", help="continue this stage from its own checkpoint")
    p.add_argument("--budget-minutes", type=float, default=None, help="wall-clock budget (default: stage config)")
    p.add_argument("--num-envs", type=int, default=1024)
    p.add_argument("--checkpoint-every-s", type=float, default=180.0)
    p.add_argument("--max-iterations", type=int, default=None)
    p.add_argument("--max-std", type=float, default=None, help="clamp the loaded policy's action std to this")
    p.add_argument("--desired-kl", type=float, default=None,
                   help="PPO's adaptive-schedule KL target for this run (default: the stage's, 0.01); lower: smaller "
                        "policy steps, e.g. to settle a late stage whose checkpoints swing")
    p.add_argument("--init-from", default=None,
                   help="checkpoint a new run starts from (default: the stage's; stage 5: models/policy/checkpoints/"
                        "stage4.pt)")
    p.add_argument("--out-dir", default=None,
                   help="checkpoints/policy.npz/card.json folder (default: models/policy; stage 5: models/policy-next)")
    e = sub.add_parser("eval-policy", help="measure the committed policy in the sim executor -> capability.json")
    e.add_argument("--trials", type=int, default=200, help="trials per cell")
    e.add_argument("--policy", default=None, help="policy .npz (default models/policy/policy.npz)")
    e.add_argument("--out", default=None, help="capability.json path (default models/capability.json)")
    e.add_argument("--quick", action="store_true", help="fewer cells (smoke)")
    e.add_argument("--cells", choices=["old", "real", "all"], default="all",
                   help="old: blocks/gaps/hurdles/turns; real: slopes/stairs/rough/thick hurdles/friction/push")
    e.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run each curve as a task on a Ray cluster (auto, ray://host:10001, or local); default "
                        "$S3D_RAY_ADDRESS, else in this process")
    x = sub.add_parser("export-policy", help="re-export models/policy/policy.npz from a stage checkpoint")
    x.add_argument("--stage", type=int, required=True, choices=[1, 2, 3, 4, 5])
    v = sub.add_parser("average-policy",
                       help="average exported policy snapshots (oldest first) into one policy.npz (SWA)")
    v.add_argument("inputs", nargs="*", help="policy .npz files, oldest first (the last one's normaliser leads)")
    v.add_argument("--stage", type=int, choices=[1, 2, 3, 4, 5], default=None,
                   help="with --last: take snapshots from runs/policy/stage<N>/snapshots")
    v.add_argument("--last", type=int, default=None, help="the last K snapshots of --stage (by steps)")
    v.add_argument("--run-id", default=None,
                   help="with --last: the run whose snapshots to take (default: the run of the newest snapshot)")
    v.add_argument("--out", required=True, help="output .npz; a card.json beside it records the sources")
    from .costs import cli as costs_cli  # collect, fit-analytical, predictors, datasheet

    costs_cli.register(sub)
    a = ap.parse_args(argv)
    if costs_cli.dispatch(a):
        return 0
    if a.cmd == "policy":
        from .train import train_stage

        if a.desired_kl is not None and not a.desired_kl > 0.0:
            p.error(f"--desired-kl must be > 0, got {a.desired_kl}")
        train_stage(a.stage, a.resume, a.budget_minutes, a.num_envs, a.checkpoint_every_s,
                    max_iterations=a.max_iterations, max_std=a.max_std, out_dir=a.out_dir, init_from=a.init_from,
                    desired_kl=a.desired_kl)
    elif a.cmd == "eval-policy":
        from .evaluate import run_eval
        from .fanout import ray_address

        run_eval(trials=a.trials, policy_path=a.policy, out_path=a.out, quick=a.quick, cells=a.cells,
                 ray=ray_address(a.ray))
    elif a.cmd == "export-policy":
        from .train import export_from_checkpoint

        print(export_from_checkpoint(a.stage))
    elif a.cmd == "average-policy":
        from .averaging import average_cli

        return average_cli(a.inputs, a.out, stage=a.stage, last=a.last, run_id=a.run_id, error=v.error)
    return 0


if __name__ == "__main__":
    sys.exit(main())
