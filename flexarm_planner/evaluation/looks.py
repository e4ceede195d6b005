"""The log of looks at the final set (docs/evaluation.md, "Log of looks at the final set").

Every evaluation of a final set is a look: ``flexarm evaluate`` on the final set appends one row
(date, commit, command, the headline figures) to the log's table, and whoever ran it records
what was decided after it.  A look after which anything was decided retires the seed
(:data:`~flexarm_planner.evaluation.goal_sets.RETIRED_FINAL_SEEDS`).  Pure: no ROS imports.
"""
from __future__ import annotations

import datetime
from pathlib import Path
from typing import Any

__all__ = ["LOG_HEADING", "UNDECIDED", "look_row", "append_look"]

LOG_HEADING = "## Log of looks at the final set"
#: the last column of a new row, until whoever ran the look fills it in
UNDECIDED = "(to record: what was decided after it; nothing: keep the seed)"


def _pair(entry: dict[str, Any] | None, key: str) -> str:
    if not entry:
        return "-"
    return " / ".join(f"{100 * entry[m][key]:.1f} %" for m in ("paper", "coupled"))


def look_row(result: dict[str, Any], share: dict[str, float] | None = None,
             date: str | None = None) -> str:
    """The log's row for a final-set evaluation ``result`` (``run_evaluation``'s dict): date,
    commit, command, BPNN's mean suppression in the paper domain, and ``share``, BPNN's share
    of PSO's mean suppression on the general requests ({"paper": .., "coupled": ..}; None:
    not measured)."""
    cfg, prov = result["config"], result["provenance"]
    if cfg["goal_set"] != "final":
        raise ValueError("only an evaluation of the final set is a look at it")
    date = date or datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d")
    share_text = (" / ".join(f"{100 * share[m]:.1f} %" for m in ("paper", "coupled"))
                  if share else "-")
    return (f"| {date} | {prov['git_commit'][:12]} | `{prov.get('command') or '(library call)'}` "
            f"(seed {cfg['seed']}, {cfg['goals']} goals) | "
            f"{_pair(result['summary'].get('bpnn'), 'mean_suppression')} | {share_text} | "
            f"{UNDECIDED} |")


def append_look(log: str | Path, row: str) -> None:
    """Append ``row`` to the table under :data:`LOG_HEADING` in the Markdown file ``log``.
    Raises ValueError when the file has no such table."""
    path = Path(log)
    lines = path.read_text().splitlines()
    try:
        start = lines.index(LOG_HEADING)
    except ValueError:
        raise ValueError(f"{path} has no '{LOG_HEADING}' section") from None
    rows = [i for i in range(start + 1, len(lines)) if lines[i].startswith("|")]
    if not rows:
        raise ValueError(f"{path}: the '{LOG_HEADING}' section has no table")
    end = rows[0]
    while end + 1 < len(lines) and lines[end + 1].startswith("|"):
        end += 1
    lines.insert(end + 1, row)
    path.write_text("\n".join(lines) + "\n")
