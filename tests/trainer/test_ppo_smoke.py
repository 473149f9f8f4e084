"""rsl-rl PPO on the env: 2 iterations with tiny nets, checkpoint round-trip, export runs in the sim executor."""

import json

import numpy as np
import pytest
import torch

from s3d_shared import maps
from s3d_shared.executor import ExecConfig, execute_plan
from s3d_shared.policy import MLPPolicy
from s3d_trainer.train import Trainer


def test_two_ppo_iterations_checkpoint_roundtrip_and_export(tiny_stage, tmp_path):
    out, run = tmp_path / "policy", tmp_path / "run"
    lines = []
    out.mkdir()
    (out / "card.json").write_text(json.dumps({"averaged": {"sources": []}}))  # an average-policy record
    tr = Trainer(tiny_stage, run_dir=run, out_dir=out, log=lines.append, command="test")
    try:
        w0 = {k: v.clone() for k, v in tr.runner.alg.actor.state_dict().items()}
        prog = tr.train(budget_minutes=5.0, max_iterations=2, chunk_iters=1)
        assert prog["iterations"] == 2 and prog["total_steps"] == 2 * 16 * 8
        assert any("steps/s" in s and "ETA" in s for s in lines)
        w1 = tr.runner.alg.actor.state_dict()
        assert any(not torch.equal(w0[k], w1[k]) for k in w0 if k.startswith("mlp."))  # PPO updated the actor
        ckpt = out / "checkpoints" / "stage1.pt"
        card = json.loads((out / "card.json").read_text())
        assert card["stages"]["1"]["total_steps"] == 2 * 16 * 8
        assert "averaged" not in card  # policy.npz is the raw export again
        # each checkpoint keeps its export as a snapshot, named by steps: the history average-policy reads
        run_id = tr.progress["run_id"]
        snap = run / "snapshots" / run_id / f"policy-{2 * 16 * 8:012d}.npz"
        assert snap.read_bytes() == (out / "policy.npz").read_bytes()
        assert MLPPolicy.load(snap).meta["run_id"] == run_id
        obs = tr.env.get_observations()
        actor = tr.runner.alg.actor
        actor.eval()
        with torch.no_grad():
            ref = actor(obs).numpy()
    finally:
        tr.close()

    # a fresh trainer resumes the checkpoint exactly (weights_only load)
    tr2 = Trainer(tiny_stage, run_dir=run, out_dir=out, log=lines.append, command="test")
    try:
        tr2.load_checkpoint(ckpt, full=True)
        assert tr2.progress["iterations"] == 2
        assert tr2.progress["run_id"] == run_id  # a resume is the same run: its snapshots go on in one folder
        for k, v in tr2.runner.alg.actor.state_dict().items():
            assert torch.equal(v, w1[k])
        assert tr2.clamp_std(0.1)  # --max-std: restart exploration of a resumed policy
        assert float(tr2.runner.alg.actor.distribution.std_param.max()) <= 0.1 + 1e-6  # float32
    finally:
        tr2.close()

    # the exported plain policy equals the torch actor and runs in the shared executor
    pol = MLPPolicy.load(out / "policy.npz")
    assert np.allclose(np.clip(ref, -5, 5), pol.act(obs["policy"].numpy()), atol=1e-5)
    plan = np.array([[1.0, 1.0, 0.0], [2.0, 1.0, 0.0]])
    cfg = ExecConfig(trials=2, approach=False, edge_timeout_base_s=0.5, edge_timeout_per_m_s=0.1)
    res = execute_plan(maps.flat(3.0, 2.0), plan, pol, cfg)
    assert res.n_trials == 2 and len(res.trials) == 2
    # closed loop, the export behaves as the torch actor it came from: the same outcome, step for step
    torch_res = execute_plan(maps.flat(3.0, 2.0), plan, TorchActor(actor, pol.meta), cfg)
    for a, b in zip(res.trials, torch_res.trials):
        assert (a.status, a.fall_reason, a.failed_edge) == (b.status, b.fall_reason, b.failed_edge)
        assert a.time_s == pytest.approx(b.time_s) and a.energy_j == pytest.approx(b.energy_j, rel=1e-3)
    # 0.75 m to walk in the 0.5 s + 0.1 s/m = 0.6 s timeout is beyond a 2-iteration policy: each trial ends on edge
    # 0 by that timeout, or earlier by a named fall
    for t in res.trials:
        assert t.status in ("fell", "timeout") and t.failed_edge == 0 and not t.success
        e = t.edges[0]
        if t.status == "timeout":
            assert e.time_s == pytest.approx(0.6, abs=0.02 + 1e-9) and t.fall_reason == ""
        else:
            assert e.time_s <= 0.6 and t.fall_reason in ("trunk_contact", "roll", "pitch", "height")


class TorchActor:
    """The rsl-rl torch actor behind the executor's policy protocol (deterministic mean action)."""

    def __init__(self, actor, meta) -> None:
        self.actor, self.meta = actor, meta
        self.obs_dim, self.action_dim = 181, 12

    def act(self, obs):
        from tensordict import TensorDict

        td = TensorDict({"policy": torch.as_tensor(np.asarray(obs, np.float32))}, batch_size=[len(obs)])
        with torch.no_grad():
            return self.actor(td).numpy()

    def reset(self, mask=None) -> None:
        pass
