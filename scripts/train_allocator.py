"""Train the ``ppo`` bandwidth allocator: PPO with parameter sharing on bandwidth_3.

The DRHC controllers (``--controller``) fly the fleet; every vehicle picks a delay vector for its
followers from the menu of ``baselines.delay_menu`` each step, rewarded with minus its
followers' coupling cost (``baselines.allocation_env``). Writes the model zip (with metadata)
and the ``VecNormalize`` statistics beside it; TensorBoard logs go to ``--tensorboard-log``.

    python scripts/train_allocator.py                       # the shipped model (~3 min CPU)
    python scripts/train_allocator.py --total-timesteps 2000 --out /tmp/alloc.zip
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from baselines.training import AllocatorTrainConfig, config_from_args, train_allocator


def main() -> None:
    cfg = config_from_args(AllocatorTrainConfig)
    result = train_allocator(cfg)
    print(
        f"saved {result.model_path} ({result.model_path.stat().st_size / 1e3:.0f} kB):"
        f" {result.agent_steps} agent-steps in {result.seconds:.1f} s"
        f" = {result.agent_steps_per_s:.0f} agent-steps/s"
    )


if __name__ == "__main__":
    main()
