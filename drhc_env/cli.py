"""``drhc-bench``: list scenarios, inspect them, run controllers and benchmark the environment.

Run ``drhc-bench --help`` (or ``python -m drhc_env --help``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import sys
from importlib.metadata import entry_points
from typing import Any

from rich.console import Console
from rich.table import Table
from rich.text import Text

import drhc_env
from drhc_env.cli_args import (
    add_controllers_option,
    add_json_option,
    add_scenario_overrides,
    add_settings_option,
)
from drhc_env.cli_run import cmd_run, jsonable, scenario_overrides
from drhc_env.cli_sweep import add_sweep_parser
from drhc_env.controller import BENCHMARK_GROUP, registered
from drhc_env.formatting import flat_summary, format_value
from drhc_env.scenarios import ScenarioError, list_scenarios, load_scenario

PLUGIN_GROUPS = {"controllers": "drhc_env.controllers", "allocators": "drhc_env.allocators"}
PERF_TARGET_RATIO = 10.0
"""DESIGN §7: raw env throughput at least 10× MPE2's simple_spread (6 agents), same run."""


def _plugins(group: str) -> list[tuple[str, str]]:
    """Registered plug-ins of an entry-point group, with the first line of their docstring."""
    out = []
    for ep in sorted(entry_points(group=group), key=lambda e: e.name):
        try:
            doc = (ep.load().__doc__ or "").strip().splitlines()
            out.append((ep.name, doc[0] if doc else ""))
        except Exception as e:
            out.append((ep.name, f"(failed to load: {type(e).__name__}: {e})"))
    return out


def cmd_list(args: argparse.Namespace, console: Console) -> int:
    """``drhc-bench list``: scenarios, controllers and allocators."""
    rows = []
    for name in list_scenarios():
        cfg = load_scenario(name)
        rows.append(
            {
                "name": name,
                "id": drhc_env.env_id(name),
                "vehicles": cfg.n_vehicles,
                "model": cfg.model_name,
                "graph": cfg.graph.kind,
                "dt": cfg.timing.dt,
                "horizon": cfg.timing.horizon,
                "source": cfg.source,
                "description": cfg.description,
            }
        )
    plugins = {k: _plugins(g) for k, g in PLUGIN_GROUPS.items()}
    if args.json:
        print(json.dumps({"scenarios": rows, **{k: dict(v) for k, v in plugins.items()}}, indent=2))
        return 0
    table = Table(title="Scenarios (sampling period δ and horizon T in s)")
    # Names, counts and times whole (a name is to be typed); model and source fold instead.
    for col in ("name", "N_v", "model", "graph", "δ", "T", "source"):
        table.add_column(col, no_wrap=col not in ("model", "source"), overflow="fold")
    for r in rows:
        table.add_row(
            str(r["name"]), str(r["vehicles"]), str(r["model"]), str(r["graph"]),
            f"{r['dt']:g}", f"{r['horizon']:g}", str(r["source"]),
        )  # fmt: skip
    console.print(table)
    for kind, items in plugins.items():
        t = Table(title=kind.capitalize())
        t.add_column("name", no_wrap=True)
        t.add_column("description")
        for name, doc in items:
            t.add_row(name, doc)
        if not items:
            t.add_row(
                "(none registered)", f"plug-ins register under entry points {PLUGIN_GROUPS[kind]!r}"
            )
        console.print(t)
    return 0


def cmd_show(args: argparse.Namespace, console: Console) -> int:
    """``drhc-bench show SCENARIO``: the validated scenario, with graph, network and faults."""
    cfg = load_scenario(args.scenario, **scenario_overrides(args))
    model = cfg.make_model()
    g = cfg.graph
    info: dict[str, Any] = {
        "name": cfg.name,
        "source": cfg.source,
        "description": cfg.description,
        "vehicles": cfg.n_vehicles,
        "model": model.describe(),
        "graph": {
            "kind": g.kind,
            "leaders": {
                f"vehicle_{i + 1}": [j + 1 for j in g.leaders(i)] for i in range(g.n_vehicles)
            },
        },
        "timing": {
            "dt": cfg.timing.dt,
            "horizon": cfg.timing.horizon,
            "N": cfg.timing.horizon_steps,
            "duration": cfg.timing.duration,
            "steps": cfg.timing.episode_steps,
        },
        "network": {
            "channel": cfg.network.channel,
            "delay": cfg.network.delay,
            "packet_bytes": cfg.network.packet_bytes,
            "bandwidth": cfg.network.bandwidth,
            "jitter_steps": cfg.network.jitter_steps,
            "loss": cfg.network.loss.kind,
        },
        "faults": [
            {
                "vehicle": f.vehicle + 1,
                "start": f.start,
                "end": f.end if math.isfinite(f.end) else None,
                "kind": f.kind,
                "delay": f.delay,
                "backup": f.backup,
            }
            for f in cfg.faults
        ],
        "targets": {"mode": cfg.targets.mode, "knowledge": cfg.targets.knowledge},
        "diagnosis": {
            "mode": cfg.diagnosis.mode,
            "extra_edges": [[i + 1, j + 1] for i, j in cfg.diagnosis.extra_edges],
            "signals_use_bandwidth": cfg.diagnosis.signals_use_bandwidth,
        },
    }
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        console.print_json(json.dumps(info))
    return 0


def cmd_perf(args: argparse.Namespace, console: Console) -> int:
    """``drhc-bench perf``: env throughput against MPE2, then the plug-ins' solver benchmarks."""
    plugins = registered(BENCHMARK_GROUP)
    wanted = [w.strip() for w in args.only.split(",") if w.strip()]
    unknown = sorted(set(wanted) - {"all", "env", "plugins", *plugins})
    if unknown or not wanted:
        raise ValueError(
            f"--only {args.only!r}: unknown part(s) {unknown}; use all, env, plugins or plug-in"
            f" benchmarks among: {', '.join(sorted(plugins))} (comma-separated)"
        )
    every = "all" in wanted
    run_plugins = sorted(p for p in plugins if every or "plugins" in wanted or p in wanted)
    status = None if args.json else console.status("measuring…")
    if status:
        status.start()
    say = None if status is None else (lambda s: status.update(f"measuring {s}"))
    out: dict[str, Any] = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count()}}
    try:
        if every or "env" in wanted:
            out["env_throughput"] = _throughput(args, say)
        for name in run_plugins:
            out[name] = plugins[name].load()(quick=args.quick, progress=say)
    finally:
        if status:
            status.stop()
    if args.json:
        print(json.dumps(jsonable(out), indent=2, allow_nan=False))
        return 0
    if "env_throughput" in out:
        _print_throughput(out["env_throughput"], console)
    for name, section in out.items():
        if name not in ("machine", "env_throughput"):
            _print_section(name, section, console)
    return 0


def _throughput(args: argparse.Namespace, say: Any) -> dict[str, Any]:
    from drhc_env.bench.throughput import throughput_benchmark

    sizes = [int(s) for s in args.sizes.split(",") if s]
    factories: dict[str, Any] = {
        "crossing_6": lambda: drhc_env.parallel_env("crossing_6"),
        "formation_lti_6": lambda: drhc_env.parallel_env("formation_lti_6"),
        "hovercraft_6": lambda: drhc_env.parallel_env("hovercraft_6"),
    }
    for n in sizes:
        factories[f"lattice_lti[{n}]"] = lambda n=n: drhc_env.parallel_env(
            "lattice_lti", vehicles=n
        )
    res = throughput_benchmark(factories, seconds=args.seconds, repeats=args.repeats, progress=say)
    mpe = res["mpe2_simple_spread_6"]
    ratios = {k: (v / mpe if mpe else None) for k, v in res["env"].items()}
    six = ratios["crossing_6"]
    return {
        "unit": "agent-steps/s (median of interleaved repeats)",
        "seconds_per_measurement": args.seconds,
        "repeats": args.repeats,
        "env_agent_steps_per_s": res["env"],
        "mpe2_simple_spread_6_agent_steps_per_s": mpe,
        "ratio_vs_mpe2": ratios,
        "target_ratio": PERF_TARGET_RATIO,
        "target_met": None if six is None else six >= PERF_TARGET_RATIO,
        "per_agent_step_us": {k: 1e6 / v for k, v in res["env"].items()},
        "samples": res["samples"],
    }


def _print_throughput(res: dict[str, Any], console: Console) -> None:
    mpe = res["mpe2_simple_spread_6_agent_steps_per_s"]
    t = Table(title="Raw env.step throughput (random actions), medians")
    for col in ("environment", "agent-steps/s", "µs per agent-step", "× MPE2"):
        t.add_column(col, justify="right" if col != "environment" else "left")
    for k, v in res["env_agent_steps_per_s"].items():
        r = res["ratio_vs_mpe2"][k]
        t.add_row(k, f"{v:,.0f}", f"{1e6 / v:.1f}", "–" if r is None else f"{r:.1f}")
    if mpe:
        t.add_row("mpe2 simple_spread (6)", f"{mpe:,.0f}", f"{1e6 / mpe:.1f}", "1.0")
    console.print(t)
    six = res["ratio_vs_mpe2"]["crossing_6"]
    if six is None:
        console.print("mpe2 is not installed (pip install mpe2): no reference ratio.")
    else:
        verdict = "met" if res["target_met"] else "NOT met"
        console.print(
            f"crossing_6 vs MPE2: {six:.1f}× (target ≥ {PERF_TARGET_RATIO:g}×: {verdict})"
        )


def _print_section(name: str, section: Any, console: Console) -> None:
    """A plug-in benchmark's nested results as a two-column table."""
    t = Table(title=name)
    t.add_column("measurement")
    t.add_column("value", justify="right")

    for key, value in flat_summary(section).items():
        if isinstance(value, list) and value and all(isinstance(v, float) for v in value):
            t.add_row(key, " … ".join(format_value(v) for v in value))  # a range (min, max)
        else:
            t.add_row(key, format_value(value))
    console.print(t)


def _add_run_parser(sub: Any) -> None:
    """The ``run`` subcommand."""
    rn = sub.add_parser(
        "run",
        help="closed-loop episode(s) of one or several controllers",
        description="Run one closed-loop episode and print its metrics. With several -c, run"
        " every controller on the same scenario, seed, delays and faults and compare them"
        " side by side.",
    )
    rn.add_argument("scenario", help="shipped scenario name or path to a .toml file")
    add_controllers_option(rn)
    add_scenario_overrides(rn)
    rn.add_argument(
        "--allocator", metavar="A", help="registered bandwidth allocator (see 'drhc-bench list')"
    )
    rn.add_argument("--seed", type=int, default=0, metavar="S", help="episode seed (default 0)")
    add_settings_option(rn)
    add_json_option(
        rn, 'exactly one JSON object: the episode summary, or {"runs": [...]} with several -c'
    )
    rn.add_argument(
        "--plot", metavar="FILE.png", help="write trajectories, formation error and distances"
    )
    rn.add_argument("--gif", metavar="FILE.gif", help="write an animation of the episode(s)")
    rn.set_defaults(func=cmd_run)


def build_parser() -> argparse.ArgumentParser:
    """The ``drhc-bench`` argument parser."""
    p = argparse.ArgumentParser(
        prog="drhc-bench",
        description="Benchmark cooperative vehicle fleets that plan over an imperfect network.",
    )
    p.add_argument("--version", action="version", version=f"drhc-env {drhc_env.__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    ls = sub.add_parser("list", help="scenarios, controllers and allocators")
    add_json_option(ls)
    ls.set_defaults(func=cmd_list)
    sh = sub.add_parser("show", help="print a validated scenario")
    sh.add_argument("scenario", help="shipped scenario name or path to a .toml file")
    add_scenario_overrides(sh)
    add_json_option(sh)
    sh.set_defaults(func=cmd_show)
    _add_run_parser(sub)
    add_sweep_parser(sub)
    from drhc_env.cli_tube import add_tube_parser  # the tube issue's command (Ch. 5)

    add_tube_parser(sub)
    pf = sub.add_parser("perf", help="performance benchmark (DESIGN §7)")
    add_json_option(pf)
    pf.add_argument("--seconds", type=float, default=1.5, help="wall time per measurement")
    pf.add_argument("--repeats", type=int, default=3, help="measurements per env (median)")
    pf.add_argument("--sizes", default="6,12,24,48", help="lattice fleet sizes to measure")
    pf.add_argument(
        "--only",
        default="all",
        metavar="PARTS",
        help="comma-separated parts: all (default), env (throughput against MPE2), plugins (every"
        " plug-in benchmark) or plug-in names (solvers, tubes, allocation, diagnosis, training, …)",
    )
    pf.add_argument("--quick", action="store_true", help="short solver episodes (smoke test)")
    pf.set_defaults(func=cmd_perf)
    from drhc_env.cli_reliability import add_reliability_parser

    add_reliability_parser(sub)
    return p


def _error(e: BaseException) -> None:
    """Print ``error: <message>`` on stderr (the message verbatim: no markup, no highlighting)."""
    Console(stderr=True).print(
        Text.assemble(("error: ", "bold red"), str(e)), highlight=False, soft_wrap=True
    )


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``drhc-bench``."""
    args = build_parser().parse_args(argv)
    console = Console(stderr=False)
    try:
        code: int = args.func(args, console)
    except (ScenarioError, ValueError) as e:
        _error(e)
        return 2
    except BrokenPipeError:
        # The reader left (`drhc-bench run ... --json | head`): stop quietly, as Unix tools do,
        # and keep the interpreter's last flush of stdout from failing again.
        with contextlib.suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE
    except OSError as e:
        _error(e)
        return 1
    except KeyboardInterrupt:
        Console(stderr=True).print("interrupted")
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())
