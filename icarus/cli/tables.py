"""Printed tables of evaluation reports (the CLI's only job with a report is to show it)."""

from __future__ import annotations

from typing import Any

from rich.table import Table

from .app import console


def _feature_label(key: str, row: dict[str, Any]) -> str:
    """A feature's table label; a feature grouped by value names its values (columns)."""
    if "values" in row:
        return f"{key} (= {', '.join(f'{v:g}' for v in row['values'])})"
    return key


def _feature_table(title: str, heads: tuple[str, str, str], features: dict[str, Any],
                   spec: str) -> Table:
    """One row per feature of an ``evaluation._by_quartile`` result: its label, the means
    over failed and over ok items, the failure rate per quartile (or per value)."""
    from ..evaluation import fmt

    table = Table(title=title)
    for name in (*heads, "Q1", "Q2", "Q3", "Q4"):
        table.add_column(name, justify="left" if name == heads[0] else "right")
    for key, row in features.items():
        table.add_row(_feature_label(key, row), fmt(row["failed_mean"]),
                      fmt(row["completed_mean"]),
                      *(fmt(v, spec) for v in row["failure_pct_by_quartile"]))
    return table


def print_track_analysis(report: dict[str, Any]) -> None:
    """The features failed tracks share, by failure rate per quartile of each feature."""
    analysis, gen = report["track_analysis"], report["tracks"]["generation"]
    console.print(_feature_table(
        "failure rate (%) by quartile of each track feature "
        f"(generator rejected {100 * gen['rejection_rate']:.0f} % of draws)",
        ("feature", "failed mean", "completed mean"), analysis["features"], ".0f"))
    gates = report.get("gate_analysis")
    if gates and gates["attempts"]:
        console.print(_feature_table(
            "loss rate (%) per gate attempt by quartile of each gate feature "
            f"({gates['losses']} of {gates['attempts']} attempts lost, "
            f"{gates['loss_pct']:.1f} %)",
            ("gate feature", "lost mean", "passed mean"), gates["features"], ".1f"))
    if analysis["worst"]:
        console.print("worst tracks: " + ", ".join(
            f"gen-seed{w['track']} ({w['gates_passed']}/{w['gates_to_pass']}, "
            f"{w['crash_cause']})" for w in analysis["worst"][:5]))


def print_report(report: dict[str, Any]) -> None:
    import numpy as np

    from ..evaluation import fmt

    m = report["metrics"]
    table = Table(title=f"{report['policy']} on {report['track']} ({report['backend']}), "
                        f"{report['episodes']} episodes, seed {report['seed']}")
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_row("start", report.get("start", "not recorded"))
    table.add_row("success rate", fmt(m["success_rate_pct"], unit=" %"))
    table.add_row("gates completed", fmt(m["gates_completed_pct"], unit=" %"))
    table.add_row("crash rate", fmt(m["crash_rate_pct"], unit=" %"))
    table.add_row("avg lap time", fmt(m["avg_lap_time"], unit=" s"))
    table.add_row("best lap time", fmt(m["best_lap_time"], unit=" s"))
    table.add_row("avg speed at gates", fmt(m["avg_speed_at_gates"], unit=" m/s"))
    table.add_row("avg episode reward", fmt(m["avg_episode_reward"]))
    for k, pct in enumerate(m["gate_reach_pct"] if "tracks" not in report else []):
        table.add_row(f"  reached gate {k + 1}", fmt(pct, unit=" %"))
    if m["crash_causes"]:
        table.add_row("crash causes", ", ".join(f"{k}: {v}" for k, v in m["crash_causes"].items()))
    best = report.get("optimal")
    if best is not None:
        table.add_row("optimal lap", fmt(best["optimal_lap_time"], ".3f", " s"))
        table.add_row("lap / optimal", fmt(best["lap_ratio"], ".3f"))
        if best["time_lost"]:
            worst = int(np.argmax(best["time_lost"]))
            table.add_row("most time lost", f"segment to gate {worst}: "
                          f"{best['time_lost'][worst]:+.2f} s")
    console.print(table)

