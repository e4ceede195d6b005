"""Where the project's data files are: the source tree when running from a checkout, else the
installed share directory of the ``flexarm`` package (``share/flexarm`` of a colcon install).

No ROS imports at module level: ``ament_index_python`` is asked only when the source tree does
not hold the file (it is part of any ROS install, and of this project's environment).
"""
from __future__ import annotations

from pathlib import Path

__all__ = ["PACKAGE", "SOURCE_ROOT", "share_file", "default_arm_file", "default_model_path",
           "default_payload_model_path", "payload_model_choice", "SHIPPED"]

#: :func:`payload_model_choice`'s answer for the shipped payload model
SHIPPED = ""

PACKAGE = "flexarm"
#: the repository root when the package runs from a checkout (editable install)
SOURCE_ROOT = Path(__file__).resolve().parent.parent


def share_file(relative: str) -> Path:
    """``relative`` (e.g. ``"config/arm.yaml"``) in the source tree if it exists there, else in
    the installed share of the ``flexarm`` package; the source-tree path when neither exists."""
    here = SOURCE_ROOT / relative
    if here.is_file():
        return here
    try:
        # optional: present in a ROS install (and the venv's wheels), absent in a bare checkout
        from ament_index_python.packages import get_package_share_directory  # type: ignore
        return Path(get_package_share_directory(PACKAGE)) / relative
    except Exception:  # noqa: BLE001 - no ament index outside a ROS install
        return here


def default_arm_file() -> str:
    """config/arm.yaml of the source tree or the installed share; "" if neither exists."""
    p = share_file("config/arm.yaml")
    return str(p) if p.is_file() else ""


def default_model_path() -> Path:
    """The shipped model: ``models/default.npz`` in the source tree or the installed share."""
    return share_file("models/default.npz")


def default_payload_model_path() -> Path:
    """The shipped payload model, which plans the requests carrying a tip payload (the
    planner's ``payload_model``; the default model declares none):
    ``models/general_families_payload.npz`` in the source tree or the installed share."""
    return share_file("models/general_families_payload.npz")


def payload_model_choice(model_file: str | None, payload_model_file: str | None) -> str | None:
    """Which payload model a planner takes, from its two model settings as text (the node's
    ``model_file`` and ``payload_model_file``; ``--model`` and ``--payload-model`` of ``flexarm
    plan --local`` and ``flexarm evaluate``; None, not given, is empty): None for a payload
    model ``none`` (any case), and for an empty one beside a model of one's own (``model_file``
    not empty: that model plans the payloads, within its own payload range); the file named;
    :data:`SHIPPED` for an empty one beside the shipped model (``model_file`` empty), the
    shipped payload model (:func:`default_payload_model_path`), which the caller checks is there
    and for its arm (``planning.bpnn.shipped_payload_model_for``)."""
    named = payload_model_file or ""
    if named.lower() == "none":
        return None
    if named:
        return named
    return SHIPPED if not model_file else None
