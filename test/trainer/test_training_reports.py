"""Every shipped model's training report names the model file's sha256 (docs/evaluation.md,
"Where every number comes from"), and it is the file's: a model retrained without its report
(or a report copied from another model) fails here."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from flexarm_planner.provenance import file_sha256

REPO = Path(__file__).resolve().parents[2]
REPORTS = sorted((REPO / "models").glob("*_training.md"))


def test_every_shipped_model_has_a_report():
    reported = {re.search(r"^- model: (\S+)", r.read_text(), flags=re.M).group(1)
                for r in REPORTS}
    shipped = {f"models/{p.name}" for p in (REPO / "models").glob("*.npz")
               if p.name != "pso_database.npz"}  # the database export, not a model
    assert shipped <= reported, f"models without a training report: {sorted(shipped - reported)}"


@pytest.mark.parametrize("report", REPORTS, ids=lambda p: p.name)
def test_report_carries_the_model_files_sha256(report):
    text = report.read_text()
    model = re.search(r"^- model: (\S+)", text, flags=re.M).group(1)
    digest = re.search(r"sha256 `([0-9a-f]{64})`", text)
    assert digest, f"{report.name} gives no sha256 of {model}"
    assert digest.group(1) == file_sha256(REPO / model), \
        f"{report.name}: {model} is not the file the report was written for"
