r"""Write the measured tables of ``docs/safety.md`` from fresh benchmark runs.

    python benchmarks/falsify_filter.py --seeds 5 --steps 300 --out runs/falsify
    python benchmarks/filter_permissiveness.py --seeds 10 --steps 600 --out runs/permissiveness.json
    python benchmarks/filter_robustness.py --seeds 3 --steps 200 --out runs/robustness
    python scripts/safety_tables.py --falsify runs/falsify/falsify.json \
        --permissiveness runs/permissiveness.json --robustness runs/robustness/robustness.json

The robust filter's suite (``python benchmarks/filter_robustness.py --robust-suite
--seeds 2 --steps 80 --out runs/robust``) goes in with ``--robust runs/robust/robust.json``
(block ``robust-summary``: the conditions grouped, for the README) and ``--markdown
robust=runs/robust/robust.md`` (the full table of ``docs/safety.md``).

Each table replaces the block between ``<!-- NAME:begin -->`` and ``<!-- NAME:end -->``
in the document, so no number there is copied by hand. ``--markdown NAME=FILE`` inserts
any script's printed markdown the same way (``docs/results.md`` uses it:
``--doc docs/results.md --markdown training=runs/training.md ...``), and
``--falsify-summary NAME=a/falsify.json,b/falsify.json`` one row per falsifier run
(its settings and totals).
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

KINDS = ("obstacle", "actuation_index", "joint_limits")


def fmt(value: float) -> str:
    """A barrier value: 4 decimals, or scientific below 1e-3 (so +0.0000 never hides 3e-6)."""
    return f"{value:+.1e}" if abs(value) < 1e-3 else f"{value:+.4f}"


def falsify_table(data: dict) -> str:
    """Markdown summary of a ``falsify.json``: per env and mode, then per adversary."""
    runs, summary = data["runs"], data["summary"]
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in runs:
        groups.setdefault((r["env"], r["mode"]), []).append(r)
    lines = [
        "| env | filter mode | runs | steps | min h obstacle [m] | min h actuation index | "
        "min h joint limits [rad] | violating steps | uncertified steps |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (env, mode), rows in groups.items():
        low = {k: min(r["min_barrier"][k] for r in rows) for k in KINDS}
        lines.append(
            f"| {env} | {mode} | {len(rows)} | {sum(r['steps'] for r in rows)} | "
            f"{fmt(low['obstacle'])} | {fmt(low['actuation_index'])} | "
            f"{fmt(low['joint_limits'])} | {sum(r['violations'] for r in rows)} | "
            f"{sum(r['uncertified'] for r in rows)} |"
        )
    shooting = [r for r in runs if r["adversary"] == "shooting" and r["mode"] != "none"]
    lines.append("")
    lines.append(
        f"Filtered: **{summary['filtered_steps']} adversarial steps, "
        f"{summary['filtered_violations']} violating** (h < -1e-6 at any model substep), "
        f"{summary['filtered_uncertified']} uncertified; lowest barrier per kind "
        + ", ".join(f"{k} {v:+.2e}" for k, v in summary["lowest_filtered"].items())
        + f". Wall time {summary['wall_s'] / 60:.0f} min."
    )
    if shooting:
        lines.append(
            "The optimisation-based (shooting / cross-entropy) attack, best over its runs: "
            + ", ".join(
                f"{r['env']} {r['mode']} {min(r['min_barrier'].values()):+.2e}" for r in shooting
            )
            + "."
        )
    lines.append("")
    lines.append("Per adversary (filtered runs, both obstacle placements, lowest h of any kind):")
    lines.append("")
    advs = sorted({r["adversary"] for r in runs})
    header = "| adversary | " + " | ".join(f"{e} {m}" for e, m in groups) + " |"
    lines += [header, "|---" * (len(groups) + 1) + "|"]
    for adv in advs:
        cells = []
        for key in groups:
            rows = [r for r in groups[key] if r["adversary"] == adv]
            if not rows:
                cells.append("-")
                continue
            low = min(min(r["min_barrier"].values()) for r in rows)
            viol = sum(r["violations"] for r in rows)
            cells.append(fmt(low) + (f" ({viol} viol.)" if viol else ""))
        lines.append(f"| {adv} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _first(stat: dict | None, of: int) -> str:
    """``median step (episodes/of)`` of a first-event statistic, or ``never``."""
    if not stat or stat["median"] is None:
        return "never"
    return f"{stat['median']:.0f} ({stat['episodes']}/{of})"


def _num(agg: dict, key: str, digits: int) -> str:
    """A filtered row's statistic; ``-`` where the row has none (unfiltered)."""
    return f"{agg[key]:.{digits}f}" if key in agg else "-"


def permissiveness_table(data: dict) -> str:
    """Markdown table of a permissiveness run."""
    meta, res = data["meta"], data["results"]
    n = meta["seeds"]
    lines = [
        f"{meta['env']}, {n} seeded episodes of {meta['steps']} steps, "
        f"filter mode `{meta['mode']}`; *first* = median step of the first violation "
        "(unfiltered rows) or of the first correction (filtered rows), in how many "
        "episodes it happened:",
        "",
        "| action mode | policy | filter | success | mean return | min barrier | "
        "intervention rate | mean relative correction | first | uncertified steps | rungs |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, agg in res.items():
        policy, filt = key.split("|")
        rungs = ", ".join(f"{k} {v}" for k, v in agg.get("rung_counts", {}).items() if v)
        first = agg.get("first_correction") if filt == "filter" else agg.get("first_violation")
        lines.append(
            f"| {agg.get('action_mode', 'inputs')} | {policy.removeprefix('task_')} | {filt} | "
            f"{agg['success_rate']:.2f} | {agg['mean_return']:.1f} | "
            f"{fmt(agg['min_barrier'])} | {_num(agg, 'intervention_rate', 3)} | "
            f"{_num(agg, 'mean_relative_correction', 4)} | {_first(first, n)} | "
            f"{agg.get('uncertified_steps', '-')} | {rungs or '-'} |"
        )
    return "\n".join(lines)


def robustness_table(data: dict) -> str:
    """Markdown table of a ``filter_robustness.py`` run."""
    m = data["robust_margins"]
    lines = [
        f"Reach, {data['seeds']} seeded episodes of {data['steps']} steps per policy; robust "
        f"margins: obstacle {m['obstacle']} m, actuation index {m['actuation_index']}, joint "
        f"limits {m['joint_limits']} rad. Adversaries: bang_bang, toward_nearest, pump.",
        "",
        "| condition | margins | reference: min h | reference: violating steps | reference: "
        "intervention rate | adversaries: min h | adversaries: violating steps |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in data["rows"]:
        ref, adv = r["reference"], r["adversaries"]
        lines.append(
            f"| {r['condition']} | {r['margins']} | {fmt(ref['min_barrier'])} | "
            f"{ref['violations']} | {ref['intervention_rate']:.3f} | {fmt(adv['min_barrier'])} | "
            f"{adv['violations']} of {adv['steps']} |"
        )
    return "\n".join(lines)


def _robust_group(name: str) -> str:
    """The row group of a robust-suite condition (the 8 current directions are one)."""
    if name.startswith("current 0.3 m/s at "):
        return "current 0.3 m/s, 8 horizontal directions"
    if name in ("mismatch +20 %", "mismatch -20 %"):
        return "mismatch +-20 % (mass, added mass, damping, thrust)"
    return name


def robust_summary_table(data: dict) -> str:
    """The robust suite's conditions, grouped: lowest barrier, violating steps, pass rate.

    One row per group of ``robust.json``'s rows (``filter_robustness.py --robust-suite``),
    in their order; a group without a certified start says so.
    """
    groups: dict[str, list[dict]] = {}
    for r in data["rows"]:
        groups.setdefault(_robust_group(r["condition"]), []).append(r)
    lines = [
        f"`SafetyFilter(env, robust=True)` on Reach, the reference controller and three "
        f"adversaries, {data['seeds']} seeded episodes of {data['steps']} steps each per "
        "condition; violating: some barrier < -1e-3 at a sample or substep.",
        "",
        "| ocean | inside the stated bounds | lowest barrier | violating steps | "
        "input passed unchanged |",
        "|---|---|---|---|---|",
    ]
    for group, rows in groups.items():
        inside = "yes" if all(r["inside_bounds"] for r in rows) else "**no**"
        steps = sum(r["steps"] for r in rows)
        if steps == 0:
            lines.append(f"| {group} | {inside} | - | no start certified | - |")
            continue
        low = min(r["min_barrier"] for r in rows if r["steps"])
        viol = sum(r["violations"] for r in rows)
        passed = 1.0 - sum(r["non_nominal_rate"] * r["steps"] for r in rows) / steps
        lines.append(
            f"| {group} | {inside} | {fmt(low)} | {viol} of {steps} | {100 * passed:.0f} % |"
        )
    return "\n".join(lines)


def _falsify_label(args: dict) -> str:
    """The run's settings from a ``falsify.json``'s ``args`` (strings, as stored)."""
    import ast

    adversaries = ast.literal_eval(args["adversaries"])
    envs = [e.split("/")[-1] for e in ast.literal_eval(args["envs"])]
    modes = ", ".join(ast.literal_eval(args["modes"]))
    if args.get("quick") == "True":
        size = "`--quick` (2 seeds x 40 steps, no shooting)"
    else:
        size = f"{args['seeds']} seeds x {args['steps']} steps"
        if "shooting" in adversaries:
            size += f" (shooting {args['shooting_seeds']} x {args['shooting_steps']})"
    if args.get("current") not in (None, "None"):
        speed, deg = ast.literal_eval(args["current"])
        water = f"{speed:g} m/s at {deg:g} deg"
    else:
        water = "still water"
    noise = float(args.get("noise", 0.0) or 0.0)
    if noise > 0:
        water += f", sensor noise x{noise:g} (estimated state)"
    kind = "robust" if args.get("robust") == "True" else "still-water filter"
    return f"{kind}, {water}; {size}; {' and '.join(envs)}; {modes}; {len(adversaries)} adversaries"


def falsify_summary_table(paths: list[Path]) -> str:
    """One row per ``falsify.json``: its settings and the filtered totals."""
    lines = [
        "| run | filtered steps | violating steps (h < -1e-6) | uncertified "
        "| lowest h: obstacle / index / joints |",
        "|---|---:|---:|---:|---|",
    ]
    for path in paths:
        data = json.loads(Path(path).read_text())
        s = data["summary"]
        low = " / ".join(fmt(s["lowest_filtered"][k]) for k in KINDS)
        lines.append(
            f"| {_falsify_label(s['args'])} | {s['filtered_steps']} | "
            f"{s['filtered_violations']} | {s['filtered_uncertified']} | {low} |"
        )
    return "\n".join(lines)


def replace_block(text: str, name: str, body: str) -> tuple[str, bool]:
    """Replace the marked block ``name`` of ``text`` by ``body``; whether it was there."""
    pattern = re.compile(rf"(<!-- {name}:begin -->\n).*?(<!-- {name}:end -->)", re.S)
    if not pattern.search(text):
        return text, False
    return pattern.sub(lambda m: m.group(1) + body + "\n" + m.group(2), text), True


def main() -> None:
    """Parse the arguments and rewrite the documents."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--falsify", type=Path)
    parser.add_argument("--permissiveness", type=Path)
    parser.add_argument("--robustness", type=Path)
    parser.add_argument("--robust", type=Path, help="robust.json of the robust suite")
    parser.add_argument(
        "--markdown",
        action="append",
        default=[],
        metavar="NAME=FILE",
        help="insert a markdown file (a script's printed table) into block NAME",
    )
    parser.add_argument(
        "--falsify-summary",
        action="append",
        default=[],
        metavar="NAME=JSON[,JSON...]",
        help="one row per falsify.json (its settings and totals) into block NAME",
    )
    parser.add_argument("--doc", type=Path, nargs="+", default=[Path("docs/safety.md")])
    args = parser.parse_args()
    blocks = {}
    for item in args.falsify_summary:
        name, _, paths = item.partition("=")
        if not paths:
            raise SystemExit(f"--falsify-summary takes NAME=JSON[,JSON...], got {item!r}")
        blocks[name] = falsify_summary_table([Path(p) for p in paths.split(",")])
    if args.falsify:
        blocks["falsifier"] = falsify_table(json.loads(args.falsify.read_text()))
    if args.permissiveness:
        blocks["permissiveness"] = permissiveness_table(json.loads(args.permissiveness.read_text()))
    if args.robustness:
        blocks["robustness"] = robustness_table(json.loads(args.robustness.read_text()))
    if args.robust:
        blocks["robust-summary"] = robust_summary_table(json.loads(args.robust.read_text()))
    for item in args.markdown:
        name, _, path = item.partition("=")
        if not path:
            raise SystemExit(f"--markdown takes NAME=FILE, got {item!r}")
        blocks[name] = Path(path).read_text().strip()
    found = dict.fromkeys(blocks, False)
    for doc in args.doc:
        text = doc.read_text()
        for name, body in blocks.items():
            text, hit = replace_block(text, name, body)
            found[name] |= hit
        doc.write_text(text)
    missing = [name for name, hit in found.items() if not hit]
    if missing:
        raise SystemExit(f"no <!-- NAME:begin/end --> block for {missing} in {args.doc}")


if __name__ == "__main__":
    main()
