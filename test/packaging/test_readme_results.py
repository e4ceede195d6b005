"""The README's results table is the committed reports' figures, cell for cell (issue 30).

Every cell of the table under README "## Results" is computed here from ``report/results.json``
(the paper's domain) and ``report/general/results.json`` (general requests), formatted as the
table shows it, and compared as text: a report regenerated without updating the README, or a
README figure edited by hand, fails.  The README must also say where each report comes from,
as its provenance records it: goal set, seed, command, git commit and model sha256.
"""
from __future__ import annotations

import json
import math
import re

import pytest

from conftest import REPO

README = REPO / "README.md"
HEADING = "## Results"
#: the set column of the table -> the report it is read from
REPORTS = {"paper's domain": REPO / "report" / "results.json",
           "general requests": REPO / "report" / "general" / "results.json"}
#: the method column -> the report's method key, in the table's order
METHODS = {"QC (quintic)": "qc", "PSO": "pso", "BPNN": "bpnn", "ZV shaper, multimode": "zv_mm",
           "ZV shaper, per joint": "zv", "ZVD shaper, per joint": "zvd"}
COLUMNS = ("set", "method", "planned", "suppression, paper model",
           "suppression, coupled simulator", "worse than QC (paper / coupled)",
           "answered with QC", "residual amplitude, coupled (mm)",
           "planning time, median (first call / repeated)")
MODELS = ("paper", "coupled")
#: below this a plan's suppression counts as worse than QC (evaluation.general_report.general_figures)
WORSE = -1e-9


def _load(path):
    return json.loads(path.read_text())


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def _time(x: float | None) -> str:
    """Three significant digits, in ms below 1 s (the reports' own format)."""
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x * 1e3:.3g} ms" if x < 1.0 else f"{x:.3g} s"


def _worse_than_qc(report: dict, method: str) -> dict[str, int]:
    ok = [s["methods"][method] for s in report["samples"] if s["methods"][method]["feasible"]]
    return {mod: sum(1 for p in ok if p["suppression"][mod] < WORSE) for mod in MODELS}


def expected_row(section: str, label: str) -> list[str]:
    """The table's row for one method of one report, from the report alone."""
    report = _load(REPORTS[section])
    m = METHODS[label]
    s = report["summary"][m]
    worse = _worse_than_qc(report, m)
    first, again = s["planning_time"], s["planning_time_repeated"]
    # the repeated time is the planner's own speed where every plan was repeated, else none
    repeated = again["median"] if again["count"] == first["count"] else None
    return [section, label,
            f"{s['feasible']} of {s['feasible'] + s['infeasible']}",
            _pct(s["paper"]["mean_suppression"]), _pct(s["coupled"]["mean_suppression"]),
            "-" if m == "qc" else f"{worse['paper']} / {worse['coupled']}",
            "-" if m == "qc" else str(s["fell_back_to_qc"]),
            f"{1000 * s['coupled']['mean_residual_amplitude']:.1f}",
            f"{_time(first['median'])} / {_time(repeated)}"]


def _section() -> str:
    text = README.read_text()
    assert HEADING + "\n" in text, f"README has no section {HEADING!r}"
    return re.split(r"^## ", text.split(HEADING + "\n", 1)[1], maxsplit=1, flags=re.M)[0]


def readme_table() -> tuple[list[str], list[list[str]]]:
    """Header and rows of the first table of the README's results section, cells stripped
    of surrounding whitespace and of bold markers."""
    lines = [ln.strip() for ln in _section().splitlines()]
    start = next(i for i, ln in enumerate(lines) if ln.startswith("|"))
    block = []
    for ln in lines[start:]:
        if not ln.startswith("|"):
            break
        block.append([c.strip().replace("**", "") for c in ln.strip("|").split("|")])
    assert len(block) > 2 and set("".join(block[1])) <= set("-: "), block[:2]
    return block[0], block[2:]


def test_the_table_has_the_expected_columns_and_rows():
    header, rows = readme_table()
    assert tuple(header) == COLUMNS
    assert [(r[0], r[1]) for r in rows] == [(sec, lab) for sec in REPORTS for lab in METHODS]


@pytest.mark.parametrize("section", list(REPORTS))
@pytest.mark.parametrize("label", list(METHODS))
def test_every_cell_is_the_reports_figure(section, label):
    _, rows = readme_table()
    (row,) = [r for r in rows if (r[0], r[1]) == (section, label)]
    assert row == expected_row(section, label), \
        (f"README's results row {section} / {label} differs from {REPORTS[section].relative_to(REPO)}"
         f": update the README table to {' | '.join(expected_row(section, label))}")


def test_the_worse_than_qc_rule_is_the_reports_own():
    # the general report stores its counts; the same rule, applied here, must give them
    report = _load(REPORTS["general requests"])
    for m, figures in report["general"].items():
        if m in report["summary"] and m != "qc":
            assert _worse_than_qc(report, m) == figures["worse_than_qc"], m


def test_bpnns_share_of_pso_is_the_general_reports():
    share = _load(REPORTS["general requests"])["general"]["bpnn_share_of_pso"]
    sentence = (f"BPNN reaches {_pct(share['paper'])} (paper model) and "
                f"{_pct(share['coupled'])} (coupled simulator) of PSO's mean suppression")
    assert sentence in " ".join(_section().split()), f"README's results lack {sentence!r}"


@pytest.mark.parametrize("section", list(REPORTS))
def test_the_readme_states_each_reports_provenance(section):
    report = _load(REPORTS[section])
    cfg, prov = report["config"], report["provenance"]
    text = " ".join(_section().split())
    for needle in (f"`{REPORTS[section].relative_to(REPO)}`", f"`{prov['command']}`",
                   f"`{prov['git_commit']}`", f"`{prov['model_sha256']}`",
                   f"goal set `{cfg['goal_set']}`", f"seed {cfg['seed']}"):
        assert needle in text, f"README's results do not say {needle!r} ({section})"
