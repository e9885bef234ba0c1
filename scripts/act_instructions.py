"""Callgrind instructions per controller ``act`` on recorded observations (issue 14).

Records one episode's observations (the controller acting in closed loop), then replays them
in a child under ``valgrind --tool=callgrind`` that counts only inside the replay loop (the one
``eval`` of the child, ``--toggle-collect=builtin_eval``): imports, the env, every problem's
build (an untimed first pass) and the controllers' resets are not counted. Two measures:

* ``unconstrained`` (default): the acts whose solve was unconstrained, replayed in order
  ``--repeats`` times through controllers reset once (``act`` directly, as
  ``drhc-bench perf --only solvers`` times it); prints instructions per act;
* ``episode``: every act of the episode through the runner's path (``act_batch`` where the
  controller has it, :func:`drhc_env.workers.act_agents`) by fresh controllers per repeat;
  prints instructions per episode, e.g. to compare ``tube_drhc`` with ``delayed_drhc``
  (``drhc-bench perf --only tubes``)::

    OPENBLAS_NUM_THREADS=1 python scripts/act_instructions.py formation_lti_3 --delay 10
    python scripts/act_instructions.py tube_lti_6 --mode episode --controller tube_drhc
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile

import numpy as np

CHILD = r"""
import sys
import numpy as np
import drhc_env
from drhc_env.workers import act_agents, batch_groups
path, scenario, controller, mode, repeats, delay = sys.argv[1:7]
repeats = int(repeats)
env = drhc_env.parallel_env(scenario, **({} if delay == "" else {"delay": int(delay)}))
data = np.load(path, allow_pickle=False)
agents = [str(a) for a in data["agents"]]
keys = [str(k) for k in data["keys"]]
use = data["use"]
steps = [{a: {k: data[f"{i}/{k}"][t] for k in keys} for i, a in enumerate(agents)}
         for t in range(use.shape[1])]
def fleet():
    return {a: drhc_env.make_controller(controller, env.agent_spec(a)) for a in agents}
ctrls = fleet()
for obs in steps:  # not counted: every problem gets built (shared per process)
    for a in agents:
        ctrls[a].act(obs[a])
fleets = [fleet() for _ in range(repeats)]  # not counted: their resets
groups = batch_groups(ctrls)
UNCONSTRAINED = (
    "for _ in range(repeats):\n"
    "    for t, obs in enumerate(steps):\n"
    "        for i, a in enumerate(agents):\n"
    "            if use[i, t]:\n"
    "                ctrls[a].act(obs[a])\n"
)
EPISODE = (
    "for ctrls in fleets:\n"
    "    for obs in steps:\n"
    "        act_agents(ctrls, agents, obs, groups)\n"
)
loop = compile(UNCONSTRAINED if mode == "unconstrained" else EPISODE, "loop", "exec")
sys.stdout.write("ready\n")  # the parent switches callgrind's instrumentation on
sys.stdout.flush()
sys.stdin.readline()
eval(loop)  # the only eval of the run: callgrind counts inside it alone
"""


def record(path: str, scenario: str, controller: str, delay: int | None) -> int:
    """Run one episode, store its observations (npz, no pickle); return the acts to replay."""
    import drhc_env
    from drhc_env.runner import make_policies

    env = drhc_env.parallel_env(scenario, **({} if delay is None else {"delay": delay}))
    obs, _ = env.reset(seed=0)
    ctrls = make_policies(env, controller, 0)
    agents = list(env.agents)
    seen: list[dict[str, dict[str, np.ndarray]]] = []
    free: list[list[bool]] = []
    while env.agents:
        seen.append({a: {k: np.array(v) for k, v in obs[a].items()} for a in agents})
        row = []
        actions = {}
        for a in agents:
            before = ctrls[a].constrained_solves
            actions[a] = ctrls[a].act(obs[a])
            row.append(ctrls[a].constrained_solves == before)
        free.append(row)
        obs, *_ = env.step(actions)
    keys = sorted(seen[0][agents[0]])
    arrays = {
        f"{i}/{k}": np.stack([s[a][k] for s in seen]) for i, a in enumerate(agents) for k in keys
    }
    use = np.array(free).T
    np.savez(path, agents=np.array(agents), keys=np.array(keys), use=use, **arrays)
    return int(use.sum())


def instructions(args: list[str]) -> int:
    """Instructions (Ir) counted inside the child's replay loop.

    The child runs uninstrumented (``--instr-atstart=no``: imports and set-up at a few times
    native speed) until it is ready; ``callgrind_control -i on`` then switches the
    instrumentation on and counting happens inside the ``eval`` only.
    """
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "cg.out")
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}
        child = subprocess.Popen(
            ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
             "--instr-atstart=no", "--collect-atstart=no", "--toggle-collect=builtin_eval",
             sys.executable, "-c", CHILD, *args],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True, env=env,
        )  # fmt: skip
        assert child.stdin is not None and child.stdout is not None
        line = child.stdout.readline()
        if line.strip() != "ready":
            raise RuntimeError(f"the replay child failed: {child.communicate()[1][-2000:]}")
        subprocess.run(["callgrind_control", "-i", "on", str(child.pid)], check=True,
                       capture_output=True)  # fmt: skip
        _, err = child.communicate("go\n")
        m = re.search(r"Collected : (\d+)", err)
        assert m is not None, err[-2000:]
        return int(m.group(1))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenario")
    p.add_argument("--controller", default="delayed_drhc")
    p.add_argument("--delay", type=int, default=None)
    p.add_argument("--mode", default="unconstrained", choices=("unconstrained", "episode"))
    p.add_argument("--repeats", type=int, default=1, help="replays counted")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "obs.npz")
        acts = record(path, args.scenario, args.controller, args.delay)
        delay = "" if args.delay is None else str(args.delay)
        total = instructions(
            [path, args.scenario, args.controller, args.mode, str(args.repeats), delay]
        )
        if args.mode == "episode":
            per = total / args.repeats
            print(f"{args.scenario} {args.controller}: {per:,.0f} instructions per episode")
        else:
            per = total / (args.repeats * acts)
            print(
                f"{args.scenario} d={delay or 'default'} {args.controller}: {per:,.0f}"
                f" instructions per unconstrained act ({acts} acts)"
            )


if __name__ == "__main__":
    main()
