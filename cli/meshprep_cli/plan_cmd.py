"""``--theta auto`` and ``meshprep plan IN``: Θ chosen from the error budget and the scene."""

from __future__ import annotations

import json
from pathlib import Path

import click

from meshprep import planning
from meshprep.pipeline import RefineSettings, plan_file


def echo_scene_plan(source: Path, max_error: float, degrees: str, domain: str, method: str,
                    position: str, triangles: str, max_faces: int | None,
                    as_json: bool) -> None:
    """Print :func:`meshprep.pipeline.plan_file` for ``source`` as a table or JSON."""
    settings = RefineSettings(theta="auto", position=position, triangles=triangles,
                              max_faces=max_faces,
                              max_error=max_error, domain=domain, method=method)
    result = plan_file(source, settings, planning.parse_degrees(degrees))
    if as_json:
        click.echo(json.dumps(result, indent=2))
        return
    click.echo(f"{source}: {result['faces_in']:,} faces; error budget {max_error:.6g}, "
               f"domain {domain}, {position} positions, {triangles} triangles")
    click.echo(f"{'degree':>6} {'loosest theta':>14} {'max angle':>10} {'faces after':>12} "
               f"{'vertices after':>15} {'added':>8} {'seconds':>8}")
    for row in result["degrees"]:
        head = f"{row['degree']:>6} "
        if row["theta"] is not None:
            head += f"{row['theta']:>14.10f} {row['max_angle_deg']:>9.3f}° "
        if "error" in row:  # unreachable, or refining to its Θ failed
            click.echo(head + (f"not refined: {row['error']}" if row["theta"] is not None
                               else row["error"]))
            continue
        mark = "  <- cheapest" if row["cheapest"] else ""
        click.echo(head + f"{row['faces_out']:>12,} {row['vertices_out']:>15,} "
                   f"{row['added_faces_pct']:>7.1f}% {row['seconds']:>8.3f}{mark}")
