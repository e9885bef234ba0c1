"""Train the ``ppo`` vehicle controller: PPO with parameter sharing on formation_lti_3.

Every vehicle of every fleet copy is one SB3 sub-env (``baselines.adapters.ParallelVecEnv``);
actions are u scaled to [−1, 1], observations the env's, flattened (``--encoding``). The fixed
delay ``--delay`` holds on every link. Writes the model zip (with its metadata) and the
``VecNormalize`` statistics beside it; TensorBoard logs go to ``--tensorboard-log``.

    python scripts/train_controller.py                      # the shipped model (~3 min CPU)
    python scripts/train_controller.py --total-timesteps 20000 --out /tmp/ctrl.zip
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from baselines.training import ControllerTrainConfig, config_from_args, train_controller


def main() -> None:
    cfg = config_from_args(ControllerTrainConfig)
    result = train_controller(cfg)
    print(
        f"saved {result.model_path} ({result.model_path.stat().st_size / 1e3:.0f} kB):"
        f" {result.agent_steps} agent-steps in {result.seconds:.1f} s"
        f" = {result.agent_steps_per_s:.0f} agent-steps/s"
    )


if __name__ == "__main__":
    main()
