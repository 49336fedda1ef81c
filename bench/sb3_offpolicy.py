"""Off-policy baselines for the RL issue: stable-baselines3's SAC (or sb3-contrib's TQC, when it is
installed) on task v1 through the project's vector env and SB3 adapter, then the 60-trial
evaluation of docs/results.md on the trained actor.

The environments are :class:`artisynth_rl.sb3.ArtiSynthVecEnv` over one batch request per step,
under SB3's ``VecNormalize`` (observations and returns); actions are symmetric ([-1, 1] mapped to
``(a + 1) / 2``). With 64 environments one SB3 step collects 64 transitions; ``--gradient-steps``
sets how many updates follow it (the update-to-data ratio is gradient steps / environments).

The trained actor is evaluated as :func:`artisynth_rl.evaluate.evaluate` evaluates a policy file
(same seeded targets, deterministic actions: SAC's tanh of its mean), and the script writes the
metrics as JSON beside SB3's model zip. The actor stays SB3's: the project's policy file holds a
Gaussian actor without the tanh squashing, so this script, not ``artisynth-rl evaluate``, is the
way to evaluate it.

    PYTHONPATH=client-py .venv/bin/python bench/sb3_offpolicy.py --algo sac --steps 2000000 \\
        --out runs/sb3_sac

(docs/training.md, "Baselines", has the command and results.)
"""

from __future__ import annotations

import argparse
import json
import time
import types
from pathlib import Path
from typing import Any

import numpy as np
import torch
from artisynth_rl.evaluate import Controller, evaluate
from artisynth_rl.server import launch_server
from artisynth_rl.vector import ArtiSynthVectorEnv

#: Run A3's task settings (docs/training.md): full observation, 100-step episodes without
#: termination, the linear tracking penalty, w_r 0.1.
TASK = {
    "observation": "full",
    "max_steps": 100,
    "terminate_on_success": False,
    "tracking_penalty": "linear",
    "weights": {"w_r": 0.1},
}


class Sb3Actor:
    """The evaluation's policy interface (``act(obs, deterministic)``) over an SB3 model."""

    def __init__(self, model: Any, vec: Any) -> None:
        self.model = model
        self.vec = vec
        # What the evaluation's timing of the network alone calls (`time_actor`).
        self.agent = types.SimpleNamespace(actor_mean=lambda x: model.actor(x, deterministic=True))

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        out: np.ndarray = self.vec.normalize_obs(obs)
        return out

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        normalized = self.vec.normalize_obs(np.asarray(obs, dtype=np.float32)[None, :])
        a, _ = self.model.predict(normalized, deterministic=deterministic)
        return (np.asarray(a[0], dtype=np.float32) + 1.0) / 2.0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--algo", choices=["sac", "tqc"], default="sac")
    p.add_argument("--steps", type=int, default=2_000_000, help="environment steps (default 2M)")
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--action", choices=["muscles", "groups", "spans"], default="spans")
    p.add_argument("--gradient-steps", type=int, default=4, help="updates per SB3 step of all envs")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--learning-rate", type=float, default=3e-4)
    p.add_argument("--learning-starts", type=int, default=10_000)
    p.add_argument("--buffer-size", type=int, default=1_000_000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--torch-threads", type=int, default=1)
    p.add_argument("--trials", type=int, default=60, help="evaluation trials (default 60, docs/results.md's)")
    p.add_argument("--out", type=Path, required=True)
    ns = p.parse_args()

    from artisynth_rl.sb3 import ArtiSynthVecEnv
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import VecNormalize

    algo: Any = SAC
    if ns.algo == "tqc":
        from sb3_contrib import TQC

        algo = TQC
    torch.set_num_threads(ns.torch_threads)
    ns.out.mkdir(parents=True, exist_ok=True)
    config = {**TASK, "action": ns.action}
    with launch_server() as server:
        venv = ArtiSynthVectorEnv(
            ns.num_envs, [server.url], "lumbar-spine", config, seed=ns.seed, symmetric_actions=True
        )
        base = ArtiSynthVecEnv(venv)
        base.seed(ns.seed)
        vec = VecNormalize(base, norm_obs=True, norm_reward=True, gamma=0.99)
        model = algo(
            "MlpPolicy",
            vec,
            learning_rate=ns.learning_rate,
            buffer_size=ns.buffer_size,
            batch_size=ns.batch_size,
            learning_starts=ns.learning_starts,
            train_freq=1,
            gradient_steps=ns.gradient_steps,
            gamma=0.99,
            seed=ns.seed,
            device="cpu",
            verbose=0,
        )
        start = time.time()
        model.learn(total_timesteps=ns.steps)
        train_s = time.time() - start
        model.save(ns.out / "model.zip")
        vec.save(str(ns.out / "vecnormalize.pkl"))
        vec.training = False
        ctrl = Controller(
            name="policy",
            label=f"SB3 {ns.algo.upper()} ({ns.action}, {ns.steps / 1e6:g}M steps)",
            kind="policy",
            config={**config, "max_steps": 100, "terminate_on_success": False},
            policy=Sb3Actor(model, vec),  # type: ignore[arg-type]
            source=str(ns.out / "model.zip"),
        )
        ev = evaluate([ctrl], [server.url], trials=ns.trials, steps=100, state_every=0)
        venv.close()
    m = ev.metrics["policy"]
    finals = np.array([float(t.distance[-1]) for t in ev.trials["policy"]])
    out = {
        "algo": ns.algo,
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(ns).items()},
        "train_s": train_s,
        "final_distance": {"mean": float(finals.mean()), "std": float(finals.std())},
        "metrics": m,
    }
    (ns.out / "eval.json").write_text(json.dumps(out, indent=2, default=float))
    print(
        f"{ns.algo}: {train_s:.0f} s; final {finals.mean():.3f} +- {finals.std():.3f} deg; "
        f"second-half error_c {m['error_c_second_half']['mean']:.3f}, error_e {m['error_e']['mean']:.3f}"
    )


if __name__ == "__main__":
    main()
