"""Callgrind instructions of the mismatch allocator (Alg. 7.1) and of the loop it is timed in.

Two figures, each as the difference of a short and a long run under ``valgrind --tool=callgrind``
(start-up, imports and set-up cancel):

- ``allocate``: instructions per ``MismatchAllocator.allocate`` call, replaying the recorded
  (observation, plan) of every vehicle-step of a bandwidth_3 episode with 0-2 steps of jitter;
- ``loop``: instructions per step of the closed loop of ``drhc-bench perf --only allocation``
  (``delayed_drhc`` on bandwidth_3 with jitter), without an allocator and with ``mismatch``,
  and their ratio (the benchmark's ratio, counted rather than timed);
- ``env``: instructions per ``env.step`` alone, replaying one episode's recorded actions, with the
  env's equal split and with the mismatch allocator's shares (what the env adds for them)::

    OPENBLAS_NUM_THREADS=1 python scripts/allocation_instructions.py
    python scripts/allocation_instructions.py --only allocate --source /tmp/main-checkout
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile

PRELUDE = """
import sys
what, reps, jitter, source = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
copies = int(sys.argv[5])
if source:  # another checkout: its packages first, past the editable install's finder
    sys.meta_path = [f for f in sys.meta_path if "editable" not in type(f).__module__]
    sys.path.insert(0, source)
import drhc_env
assert not source or drhc_env.__file__.startswith(source), drhc_env.__file__
overrides = {"jitter_steps": jitter} if jitter else {}
"""

ALLOCATE = """
env = drhc_env.parallel_env("bandwidth_3", **overrides)
specs = {a: env.agent_spec(a) for a in env.possible_agents}
ctrls = {a: drhc_env.make_controller("delayed_drhc", s) for a, s in specs.items()}
allocs = {a: drhc_env.make_allocator("mismatch", s) for a, s in specs.items()}
obs, _ = env.reset(seed=0)
calls = []
while env.agents:
    acts = {}
    for a in env.agents:
        act = ctrls[a].act(obs[a])
        act["alloc"] = allocs[a].allocate(obs[a], act["plan"])
        calls.append((a, obs[a], act["plan"]))
        acts[a] = act
    obs, *_ = env.step(acts)
import copy
for a, al in allocs.items():
    al.reset(specs[a], 0)
fresh = [copy.deepcopy(allocs) for _ in range(copies)]  # as many in every run: set-up cancels
for rep in range(reps):
    for a, o, p in calls:
        fresh[rep][a].allocate(o, p)
print("CALLS", len(calls))
"""

LOOP = """
import copy
from controllers.allocators.benchmark import _Loop
loop = _Loop(overrides, "mismatch" if what.endswith("mismatch") else None)
loop.episode()  # warm-up: the QPs of every coupling pattern are built
env, specs = loop.env, loop.specs
for a, al in loop.allocs.items():
    al.reset(specs[a], 0)
fresh = [copy.deepcopy(loop.allocs) for _ in range(copies)]  # reset outside the count, as timed
record = what.startswith("env")
if record:  # the actions of one episode, replayed into env.step alone
    obs, _ = env.reset(seed=0)
    allocs, script = fresh.pop(), []
    while env.agents:
        acts = loop.actions(obs, allocs)
        script.append(acts)
        obs, *_ = env.step(acts)
print("CALLS", env.max_steps)
for rep in range(reps):
    obs, _ = env.reset(seed=0)
    if record:
        for acts in script:
            env.step(acts)
        continue
    allocs = fresh[rep]
    while env.agents:
        obs, *_ = env.step(loop.actions(obs, allocs))
"""


def instructions(what: str, reps: int, jitter: int, source: str, copies: int) -> tuple[int, int]:
    """(total instructions, calls or steps per repeat) of one child run."""
    body = ALLOCATE if what == "allocate" else LOOP
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "cg.out")
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}
        res = subprocess.run(
            ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable,
             "-c", PRELUDE + body, what, str(reps), str(jitter), source, str(copies)],
            capture_output=True, text=True, env=env, check=True,
        )  # fmt: skip
        m = re.search(r"Collected : (\d+)", res.stderr)
        n = re.search(r"CALLS (\d+)", res.stdout)
        assert m is not None and n is not None, res.stderr[-2000:]
        return int(m.group(1)), int(n.group(1))


def per_unit(what: str, short: int, long: int, jitter: int, source: str) -> float:
    """Instructions per allocate call (``allocate``) or per loop step (``none``, ``mismatch``)."""
    a, n = instructions(what, short, jitter, source, long)
    b, _ = instructions(what, long, jitter, source, long)
    return (b - a) / ((long - short) * n)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", choices=("allocate", "loop", "env"), default=None)
    p.add_argument("--jitter", type=int, default=2, help="channel jitter in steps (0: shipped)")
    p.add_argument("--short", type=int, default=1)
    p.add_argument("--long", type=int, default=4)
    p.add_argument("--source", default="", help="measure the checkout in this directory")
    args = p.parse_args()
    if args.only in (None, "allocate"):
        per = per_unit("allocate", args.short, args.long, args.jitter, args.source)
        print(f"allocate            {per:12,.0f} instructions/call", flush=True)
    if args.only in (None, "loop"):
        none = per_unit("none", args.short, args.long, args.jitter, args.source)
        mism = per_unit("mismatch", args.short, args.long, args.jitter, args.source)
        print(f"loop, no allocator  {none:12,.0f} instructions/step", flush=True)
        print(f"loop, mismatch      {mism:12,.0f} instructions/step", flush=True)
        print(f"ratio               {mism / none:12.3f}", flush=True)
    if args.only in (None, "env"):
        none = per_unit("env_none", args.short, args.long, args.jitter, args.source)
        mism = per_unit("env_mismatch", args.short, args.long, args.jitter, args.source)
        print(f"env.step, equal     {none:12,.0f} instructions/step", flush=True)
        print(f"env.step, mismatch  {mism:12,.0f} instructions/step", flush=True)


if __name__ == "__main__":
    main()
