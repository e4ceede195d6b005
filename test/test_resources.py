"""Where the data files are, and which payload model a planner takes
(flexarm_planner.resources)."""
from __future__ import annotations

import pytest

from flexarm_planner.resources import (SHIPPED, default_model_path, default_payload_model_path,
                                       payload_model_choice)


@pytest.mark.parametrize("model_file, payload_model_file, expected", [
    ("", "", SHIPPED),                          # the shipped node: both shipped models
    (None, None, SHIPPED),                      # the CLI's flags not given
    ("", "none", None),
    ("", "NONE", None),
    ("my_arm.npz", "", None),                   # a model of one's own plans its payloads
    ("my_arm.npz", None, None),
    ("none", "", None),                         # no model, no payload model
    ("my_arm.npz", "my_payloads.npz", "my_payloads.npz"),
    ("", "my_payloads.npz", "my_payloads.npz"),
    ("my_arm.npz", "none", None),
])
def test_payload_model_choice_follows_the_two_settings(model_file, payload_model_file,
                                                       expected):
    assert payload_model_choice(model_file, payload_model_file) == expected


def test_shipped_models_are_two_files_of_the_models_folder():
    assert default_model_path().name == "default.npz"
    assert default_payload_model_path().name == "general_families_payload.npz"
    assert default_payload_model_path().parent == default_model_path().parent
    assert default_payload_model_path().is_file()
