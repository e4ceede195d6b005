"""Shallow BPNN that predicts the via-point correction online (paper Sec. III.C, eq. 56-67).

Input IN = [Q, X0] ((8 + 3N) n = 51 values for the paper's arm), one hidden
layer of 256 tanh units, linear output ADN = the normalised adjustment
AD = X_pso - X0 (3 n N = 27 values).  Final via-points OU = X0 + AD (Fig. 13).
Beyond the paper, AD is divided by the motion's size (:func:`motion_scale`) before
the min-max normalisation, so that small and large moves are learned equally well.
Every input and output feature is min-max normalised to [-1, 1] with the
training set's statistics (constant features map to 0), stored with the model.

Training uses torch (mini-batch Adam on the MSE, eq. 62-67); online inference
is numpy (two small matrix products: faster than torch for one request).

Database exemplars (beyond the paper): the model file also keeps its training set as
(request key, normalised target) pairs, float32.  Online, the corrections of the requests
nearest to the new one are transferred to it (:meth:`BpnnModel.nearest_via_points`) and
scored beside the network's own (:class:`flexarm_planner.planning.planner.Planner`): the network
interpolates smoothly, the exemplars keep the database's sharp features (on two development
sets of 100 goals, benchmarks/exemplar_ablation.py; docs/planning.md).

Model file: a ``.npz`` (zip with CRC, so truncation is detected) holding the
weights, the normalisation, the exemplars (optional) and a JSON ``meta`` entry: format
version, arm fingerprint, stiffness formula, n_via, training domain, dataset size and
hash, training losses and the command that made it.
No ROS imports.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import time
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Callable

import numpy as np
from numba import njit

from flexarm_planner.errors import ConfigurationError
from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.cost import (FINETUNE_LIMIT_POWER, FINETUNE_LIMIT_WEIGHT,
                                          blended_cost)
from flexarm_planner.physics.coupled import coupled_objective_batch
from flexarm_planner.physics.trajectory import limit_violation
from flexarm_planner.physics.vibration import objective_batch
from flexarm_planner.planning.qc import (modal_phase, motion_scale, request_features,
                                         via_point_coefficients, x0_via_points)
from flexarm_planner.serialization import jsonable

__all__ = ["FORMAT_VERSION", "ModelFileError", "BpnnModel", "network_input", "train_bpnn",
           "dataset_hash", "MinMax", "mirror_groups", "general_input", "INPUT_KINDS", "validation_split", "mirror_augment",
           "finetune_bpnn"]

FORMAT_VERSION = 3  # 2: targets divided by motion_scale; 3: the input kind in the meta
#: versions this flexarm reads (2: the paper's inputs, written before the input kinds)
READABLE_VERSIONS = (2, 3)

#: The network inputs a model can take (``BpnnModel.inputs``):
#: ``paper``: IN = [Q, X0] ((8 + 3 N) n values, eq. 56), the paper's network;
#: ``general``: the request in the arm's own coordinates, 2 n values (:func:`general_input`).
INPUT_KINDS = ("paper", "general")


class ModelFileError(ConfigurationError):
    """A model file that is missing, corrupt, of another format version, or for another arm."""


def network_input(start: np.ndarray, goal: np.ndarray, duration: float, n_via: int = 3) -> np.ndarray:
    """IN = [Q, X0] flattened, ((8 + 3 N) n,), for (n, 3) start and goal states."""
    q = request_features(start, goal, duration)
    x0 = x0_via_points(start, goal, duration, n_via)
    return np.concatenate([q.ravel(), x0.ravel()])


def general_input(features: np.ndarray, arm: ArmParameters | None = None) -> np.ndarray:
    """The general network's input from Q (..., n, 8) (eq. 46): (..., 2 n) =
    [theta_0 of joints 2..n, theta_f - theta_0 of joints 1..n, T], and with ``arm`` also
    [sin Phi, cos Phi] (..., 4 n in all) of each joint's modal phase over the motion
    (:func:`~flexarm_planner.planning.qc.modal_phase`).

    The planar arm has no gravity, so both models are unchanged by a common shift of joint
    1 (its start angle is left out) and by the mirror theta -> -theta (the network is odd in
    the angles, :attr:`BpnnModel.symmetric`).  Only rest-to-rest requests are in a general
    model's domain, so the boundary rates are not inputs."""
    q = np.asarray(features, dtype=float)
    base = [q[..., 1:, 0], q[..., :, 4] - q[..., :, 0], q[..., :1, 7]]
    if arm is not None:
        phi = modal_phase(arm, q[..., :, 0], q[..., :, 4], q[..., 0, 7])
        base += [np.sin(phi), np.cos(phi)]
    return np.concatenate(base, axis=-1)


@dataclasses.dataclass
class MinMax:
    """Min-max map of each feature to [-1, 1] (eq. 60-61, as the spec reads them).

    Constant features (span below 1e-12) map to 0 and back to their value.  Both maps are
    stored as one affine map each (they run on every online request)."""

    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self) -> None:
        self.lo = np.asarray(self.lo, dtype=float)
        self.hi = np.asarray(self.hi, dtype=float)
        span = self.hi - self.lo
        varies = span > 1e-12
        half = np.where(varies, 0.5 * span, 0.0)
        self._fwd_gain = np.where(varies, 1.0 / np.where(varies, half, 1.0), 0.0)
        self._fwd_offset = -(self.lo + half) * self._fwd_gain  # 0 where the gain is 0
        self._inv_gain = half
        self._inv_offset = self.lo + half

    @property
    def forward_gain(self) -> np.ndarray:
        """g of the forward map x -> g x + o (0 for constant features)."""
        return self._fwd_gain

    @property
    def forward_offset(self) -> np.ndarray:
        """o of the forward map x -> g x + o."""
        return self._fwd_offset

    @property
    def half_span(self) -> np.ndarray:
        """(hi - lo) / 2, 0 for constant features: d inverse / d z."""
        return self._inv_gain

    @classmethod
    def fit(cls, x: np.ndarray) -> "MinMax":
        return cls(np.min(x, axis=0), np.max(x, axis=0))

    def forward(self, x: np.ndarray) -> np.ndarray:
        """x -> 2 (x - lo) / (hi - lo) - 1."""
        return x * self._fwd_gain + self._fwd_offset

    def inverse(self, z: np.ndarray) -> np.ndarray:
        """z -> (z + 1) (hi - lo) / 2 + lo."""
        return z * self._inv_gain + self._inv_offset

    def forward_subset(self, x: np.ndarray, index: np.ndarray) -> np.ndarray:
        """:meth:`forward` of the features ``index`` only: x (..., len(index))."""
        return x * self._fwd_gain[index] + self._fwd_offset[index]


def exemplar_key_index(input_norm: MinMax, n_joints: int) -> np.ndarray:
    """Indices into IN of the request features Q (the first 8 n) that vary over the training
    set: the coordinates of the exemplar search (constant ones carry no distance)."""
    return np.nonzero(input_norm.half_span[:8 * n_joints] > 0)[0]


def dataset_hash(inputs: np.ndarray, targets: np.ndarray) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(inputs, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(targets, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


@dataclasses.dataclass
class BpnnModel:
    """Trained network and everything needed to use it safely.

    Weights: W1 (I, H), b1 (H,), W2 (H, O), b2 (O,).  ``domain`` holds the
    training domain: ``start_lower/upper`` (n, 3), ``goal_lower/upper`` (n, 3),
    ``duration_lower/upper`` (s)."""

    W1: np.ndarray
    b1: np.ndarray
    W2: np.ndarray
    b2: np.ndarray
    input_norm: MinMax
    output_norm: MinMax
    arm_fingerprint: str
    stiffness_formula: str
    n_joints: int
    n_via: int
    domain: dict[str, Any]
    dataset: dict[str, Any]
    training: dict[str, Any] = dataclasses.field(default_factory=dict)
    format_version: int = FORMAT_VERSION
    #: (E, K) normalised request features Q (eq. 46) of the training samples, only the K
    #: features that vary in the training set (:func:`exemplar_key_index`); None: no exemplars
    exemplar_keys: np.ndarray | None = None
    #: (E, O) their normalised targets ADN
    exemplar_outputs: np.ndarray | None = None
    #: what the network reads (:data:`INPUT_KINDS`)
    inputs: str = "paper"
    #: the network is odd under the mirror theta -> -theta (``general`` only): it computes
    #: (g(x) - g(mirror x)) / 2 of its tanh layer g, so the mirrored request gets exactly the
    #: mirrored correction (b2 is then unused)
    symmetric: bool = False
    #: for a general network with modal-phase inputs (:func:`general_input`): the arm they
    #: are computed for (stored in the model file; its fingerprint is the model's)
    phase_arm: ArmParameters | None = None

    def __post_init__(self) -> None:
        if self.phase_arm is not None and self.phase_arm.fingerprint() != self.arm_fingerprint:
            raise ValueError("the model's phase arm is not the arm it was trained for")
        if self.inputs not in INPUT_KINDS:
            raise ValueError(f"network inputs must be one of {INPUT_KINDS}, got {self.inputs!r}")
        if self.symmetric and self.inputs != "general":
            raise ValueError("only a general network can be mirror-symmetric")
        n = self.n_joints
        # the angle features change sign under the mirror (their normalisation must be odd)
        self._angles = 2 * n - 1 if self.inputs == "general" else 0
        if self.symmetric:
            lo, hi = self.input_norm.lo[:self._angles], self.input_norm.hi[:self._angles]
            if not np.allclose(lo, -hi):
                raise ValueError("a mirror-symmetric network needs an odd normalisation of its "
                                 "angle inputs (lo = -hi)")
        # the domain box as arrays once (the file stores lists): it is checked on every request
        d = self.domain
        self._domain_box = tuple(np.asarray(d[f"{w}_{b}"], dtype=float)
                                 for w in ("start", "goal") for b in ("lower", "upper"))
        if (self.exemplar_keys is None) != (self.exemplar_outputs is None):
            raise ValueError("exemplar_keys and exemplar_outputs come together")
        self._key_index = (exemplar_key_index(self.input_norm, self.n_joints)
                           if self.inputs == "paper" else np.arange(self.W1.shape[0]))
        if self.exemplar_keys is not None:
            self.exemplar_keys = np.ascontiguousarray(self.exemplar_keys, dtype=np.float32)
            self.exemplar_outputs = np.ascontiguousarray(self.exemplar_outputs, dtype=np.float32)
            E = self.exemplar_keys.shape[0]
            K = self._key_index.size
            O = self.W2.shape[1]
            if (self.exemplar_keys.shape != (E, K) or self.exemplar_outputs.shape != (E, O)
                    or E == 0):
                raise ValueError(f"exemplars: keys {self.exemplar_keys.shape} and outputs "
                                 f"{self.exemplar_outputs.shape}, expected (E, {K}) and (E, {O})")

    @property
    def n_exemplars(self) -> int:
        return 0 if self.exemplar_keys is None else int(self.exemplar_keys.shape[0])

    # ------------------------------------------------------------------ inference
    def predict_normalised(self, features: np.ndarray) -> np.ndarray:
        """ADN for normalised inputs (..., I) -> (..., O)."""
        if self.symmetric:
            a = self._angles
            za = features[..., :a] @ self.W1[:a]
            zt = features[..., a:] @ self.W1[a:] + self.b1
            return 0.5 * (np.tanh(zt + za) - np.tanh(zt - za)) @ self.W2
        return np.tanh(features @ self.W1 + self.b1) @ self.W2 + self.b2

    def predict_adjustment(self, features: np.ndarray) -> np.ndarray:
        """AD / motion_scale for raw inputs (..., I) (IN, or :func:`general_input`) -> (..., O)."""
        return self.output_norm.inverse(self.predict_normalised(self.input_norm.forward(features)))

    def network_input(self, features: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """This model's raw input for a request's Q (n, 8) and X0 (N, n, 3): IN = [Q, X0]
        (``paper``) or :func:`general_input` (``general``), (I,)."""
        if self.inputs == "general":
            return general_input(features, self.phase_arm)
        return np.concatenate([features.ravel(), x0.ravel()])

    def predict_via_points(self, features: np.ndarray, x0: np.ndarray,
                           scale: np.ndarray) -> np.ndarray:
        """OU = X0 + AD * scale, (N, n, 3), for one request (Fig. 13): its features Q (n, 8),
        X0 (N, n, 3) and motion scale (N, n, 3) (as :class:`PlanRequest` holds them)."""
        ad = self.predict_adjustment(self.network_input(features, x0))
        return x0 + ad.reshape(x0.shape) * scale

    def request_key(self, start: np.ndarray, goal: np.ndarray, duration: float) -> np.ndarray:
        """The request's coordinates in the exemplar search, (K,): its normalised request
        features Q (eq. 46, 60), only those that vary in the training set, as
        :attr:`exemplar_keys` stores the training requests."""
        return self._exemplar_query(request_features(start, goal, duration))

    def _exemplar_query(self, features: np.ndarray) -> np.ndarray:
        """The normalised exemplar coordinates (K,) of a request's Q (n, 8)."""
        q = (general_input(features, self.phase_arm) if self.inputs == "general"
             else features.ravel())
        return self.input_norm.forward_subset(q[self._key_index], self._key_index)

    def via_points(self, start: np.ndarray, goal: np.ndarray, duration: float) -> np.ndarray:
        """OU (N, n, 3) for the (n, 3) states ``start``, ``goal`` and ``duration`` s
        (:meth:`predict_via_points` with the derived values computed here)."""
        x0 = x0_via_points(start, goal, duration, self.n_via)
        return self.predict_via_points(request_features(start, goal, duration), x0,
                                       motion_scale(start, goal, duration, self.n_via))

    def nearest_via_points(self, features: np.ndarray, x0: np.ndarray, scale: np.ndarray,
                           k: int) -> np.ndarray:
        """The corrections of the ``k`` training requests nearest to this one, transferred to
        it: X0 + AD_e * scale, (k', N, n, 3) with k' = min(k, exemplars), nearest first
        (Euclidean in the normalised request features Q (n, 8); empty without exemplars).

        AD / motion_scale is what the network learns (nearly invariant to the move's size),
        so a neighbour's normalised correction is a candidate for this request too; the
        planner scores it like the network's and keeps the better."""
        if self.exemplar_keys is None or k <= 0:
            return np.empty((0,) + x0.shape)
        near = np.empty(min(int(k), self.n_exemplars), dtype=np.int64)
        _nearest(self.exemplar_keys, self._exemplar_query(features), near)
        ad = self.output_norm.inverse(self.exemplar_outputs[near].astype(float))
        return x0 + ad.reshape((near.size,) + x0.shape) * scale

    def exemplar_via_points(self, start: np.ndarray, goal: np.ndarray, duration: float,
                            k: int) -> np.ndarray:
        """:meth:`nearest_via_points` for the (n, 3) states ``start``, ``goal`` and
        ``duration`` s, the derived values computed here: (k', N, n, 3)."""
        return self.nearest_via_points(request_features(start, goal, duration),
                                       x0_via_points(start, goal, duration, self.n_via),
                                       motion_scale(start, goal, duration, self.n_via), k)

    # ------------------------------------------------------------------ domain
    def domain_violations(self, start: np.ndarray, goal: np.ndarray, duration: float,
                          tolerance: float = 1e-6) -> list[str]:
        """Human-readable reasons why a request lies outside the training domain (empty: inside)."""
        d = self.domain
        s_lo, s_hi, g_lo, g_hi = self._domain_box
        out = []
        for name, value, lo, hi in (("start", np.asarray(start, float), s_lo, s_hi),
                                    ("goal", np.asarray(goal, float), g_lo, g_hi)):
            bad = (value < lo - tolerance) | (value > hi + tolerance)
            for j, c in zip(*np.nonzero(bad)):
                comp = ("position", "velocity", "acceleration")[c]
                out.append(f"{name} {comp} of joint {j + 1} = {value[j, c]:.6g} is outside the "
                           f"training domain [{lo[j, c]:.6g}, {hi[j, c]:.6g}]")
        if not (d["duration_lower"] - tolerance <= duration <= d["duration_upper"] + tolerance):
            out.append(f"duration {duration:.6g} s is outside the training domain "
                       f"[{d['duration_lower']:.6g}, {d['duration_upper']:.6g}] s")
        return out

    def check_arm(self, arm: ArmParameters) -> None:
        """Raise ModelFileError unless the model was trained for ``arm``."""
        if arm.n != self.n_joints:
            raise ModelFileError(f"model is for a {self.n_joints}-joint arm, this arm has {arm.n}")
        if arm.fingerprint() != self.arm_fingerprint:
            raise ModelFileError(
                f"model was trained for arm {self.arm_fingerprint} (stiffness formula "
                f"{self.stiffness_formula}), this arm is {arm.fingerprint()} (stiffness formula "
                f"{arm.stiffness_formula}); retrain with `flexarm train` for this arm")

    # ------------------------------------------------------------------ file format
    def meta(self) -> dict[str, Any]:
        return {"format": "flexarm-bpnn", "format_version": self.format_version,
                "arm_fingerprint": self.arm_fingerprint,
                "stiffness_formula": self.stiffness_formula, "n_joints": self.n_joints,
                "n_via": self.n_via, "hidden": int(self.W1.shape[1]),
                "domain": jsonable(self.domain), "dataset": jsonable(self.dataset),
                "training": jsonable(self.training), "inputs": self.inputs,
                "symmetric": bool(self.symmetric),
                "phase_arm": None if self.phase_arm is None else jsonable(self.phase_arm.to_dict())}

    def save(self, path: str | Path) -> None:
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, W1=self.W1, b1=self.b1, W2=self.W2, b2=self.b2,
                                in_lo=self.input_norm.lo, in_hi=self.input_norm.hi,
                                out_lo=self.output_norm.lo, out_hi=self.output_norm.hi,
                                meta=np.array(json.dumps(self.meta())),
                                **({} if self.exemplar_keys is None else
                                   {"exemplar_keys": self.exemplar_keys,
                                    "exemplar_outputs": self.exemplar_outputs}))
        tmp.replace(path)  # atomic: a crash never leaves a half-written model

    @classmethod
    def load(cls, path: str | Path, arm: ArmParameters | None = None) -> "BpnnModel":
        """Load a model file; with ``arm`` also check that it belongs to that arm."""
        path = Path(path)
        if not path.is_file():
            raise ModelFileError(f"model file not found: {path}")
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in ("W1", "b1", "W2", "b2", "in_lo", "in_hi", "out_lo",
                                            "out_hi", "meta")}
                # optional (models made before them plan with the network alone)
                arrays.update({k: z[k] for k in ("exemplar_keys", "exemplar_outputs")
                               if k in z.files})
            meta = json.loads(str(arrays["meta"]))
        except (zipfile.BadZipFile, KeyError, ValueError, OSError, EOFError) as exc:
            raise ModelFileError(f"model file {path} is corrupt or not a flexarm model: {exc}") from None
        if meta.get("format") != "flexarm-bpnn":
            raise ModelFileError(f"model file {path} is not a flexarm BPNN model")
        if meta.get("format_version") not in READABLE_VERSIONS:
            raise ModelFileError(f"model file {path} has format version {meta.get('format_version')},"
                                 f" this flexarm reads versions "
                                 f"{', '.join(map(str, READABLE_VERSIONS))}")
        inputs = meta.get("inputs", "paper")
        W1, W2 = arrays["W1"], arrays["W2"]
        if W1.ndim != 2 or W2.ndim != 2 or W1.shape[1] != W2.shape[0]:
            raise ModelFileError(f"model file {path} has inconsistent weight shapes")
        n_joints, n_via = int(meta["n_joints"]), int(meta["n_via"])
        phase_arm = (None if meta.get("phase_arm") is None
                     else ArmParameters.from_dict(meta["phase_arm"]))
        expected_in = ((8 + 3 * n_via) * n_joints if inputs == "paper"
                       else (4 if phase_arm is not None else 2) * n_joints)
        if W1.shape[0] != expected_in or W2.shape[1] != 3 * n_via * n_joints:
            raise ModelFileError(f"model file {path}: weight shapes {W1.shape}, {W2.shape} do not "
                                 f"match a {n_joints}-joint arm with {n_via} via-points")
        try:
            model = cls(W1=W1, b1=arrays["b1"], W2=W2, b2=arrays["b2"],
                        input_norm=MinMax(arrays["in_lo"], arrays["in_hi"]),
                        output_norm=MinMax(arrays["out_lo"], arrays["out_hi"]),
                        arm_fingerprint=meta["arm_fingerprint"],
                        stiffness_formula=meta["stiffness_formula"], n_joints=n_joints,
                        n_via=n_via, domain=meta["domain"], dataset=meta["dataset"],
                        training=meta.get("training", {}), format_version=meta["format_version"],
                        exemplar_keys=arrays.get("exemplar_keys"),
                        exemplar_outputs=arrays.get("exemplar_outputs"), inputs=inputs,
                        symmetric=bool(meta.get("symmetric", False)), phase_arm=phase_arm)
        except ValueError as exc:
            raise ModelFileError(f"model file {path}: {exc}") from None
        if arm is not None:
            model.check_arm(arm)
        return model


@njit(cache=True, nogil=True)
def _nearest(keys, q, out):
    """Indices of the len(out) rows of ``keys`` (E, K) nearest to ``q`` (K,) (Euclidean),
    nearest first, the lower index first on ties; compiled: it runs on every request."""
    k = out.shape[0]
    best = np.full(k, np.inf)
    for e in range(keys.shape[0]):
        d = 0.0
        for j in range(keys.shape[1]):
            diff = keys[e, j] - q[j]
            d += diff * diff
        if d < best[k - 1]:
            i = k - 1
            while i > 0 and best[i - 1] > d:  # insertion into the sorted short list
                best[i] = best[i - 1]
                out[i] = out[i - 1]
                i -= 1
            best[i] = d
            out[i] = e


def domain_from_samples(starts: np.ndarray, goals: np.ndarray, durations: np.ndarray) -> dict:
    """Training domain = the bounding box of the training requests."""
    return {"start_lower": starts.min(axis=0), "start_upper": starts.max(axis=0),
            "goal_lower": goals.min(axis=0), "goal_upper": goals.max(axis=0),
            "duration_lower": float(np.min(durations)), "duration_upper": float(np.max(durations))}


def _request_key(start: np.ndarray, goal: np.ndarray, duration: float) -> bytes:
    # + 0.0 folds -0.0 into 0.0, so a mirrored zero matches
    return (np.round(np.concatenate([np.ravel(start), np.ravel(goal), [duration]]), 9)
            + 0.0).tobytes()


def mirror_groups(starts: np.ndarray, goals: np.ndarray, durations: np.ndarray) -> np.ndarray:
    """Group label (S,) int of each request: a request, its mirror image theta -> -theta and
    any repeat of either share one label (the one exact symmetry the fit uses,
    :func:`mirror_augment`; the symmetric 7^3 grid holds such pairs itself).

    Requests are compared rounded to 1e-9.  Labels are 0, 1, ... in order of first
    appearance."""
    starts, goals = np.asarray(starts, float), np.asarray(goals, float)
    durations = np.asarray(durations, float)
    label: dict[bytes, int] = {}
    out = np.empty(len(goals), dtype=np.int64)
    count = 0
    for i in range(len(goals)):
        k = _request_key(starts[i], goals[i], durations[i])
        km = _request_key(-starts[i], -goals[i], durations[i])
        g = label.get(k, label.get(km))
        if g is None:
            g, count = count, count + 1
        label[k] = label[km] = g
        out[i] = g
    return out


def validation_split(size: int, fraction: float, seed: int,
                     groups: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Seeded split of ``size`` samples: (validation indices, training indices), sorted.

    With ``groups`` ((size,) labels, e.g. :func:`mirror_groups`) whole groups are drawn: a
    seeded permutation of the groups, taken until the validation part holds at least
    ``round(fraction * size)`` samples, so that no validation sample has a member of its
    group (its mirror twin) in the training part.  Without, each sample is its own group."""
    n_val = int(round(fraction * size)) if size > 1 else 0
    if groups is None:
        order = np.random.default_rng(seed).permutation(size)
        return np.sort(order[:n_val]), np.sort(order[n_val:])
    groups = np.asarray(groups)
    if groups.shape != (size,):
        raise ValueError(f"groups has shape {groups.shape}, expected ({size},)")
    labels = np.unique(groups)
    order = np.random.default_rng(seed).permutation(labels.size)
    counts = np.array([np.count_nonzero(groups == g) for g in labels[order]])
    taken = int(np.searchsorted(np.cumsum(counts), n_val)) + 1 if n_val else 0
    if taken >= labels.size and labels.size > 1:
        taken = labels.size - 1  # leave at least one group to train on
    val = np.isin(groups, labels[order[:taken]])
    return np.nonzero(val)[0], np.nonzero(~val)[0]


def train_bpnn(arm: ArmParameters, starts: np.ndarray, goals: np.ndarray, durations: np.ndarray,
               via_points: np.ndarray, *, hidden: int = 256, epochs: int = 3000,
               batch_size: int = 64, learning_rate: float = 3e-3, weight_decay: float = 0.0,
               validation_fraction: float = 0.1, seed: int = 0, n_via: int = 3,
               domain: dict | None = None,
               progress: Callable[[int, float, float], None] | None = None,
               max_seconds: float | None = None,
               exemplars: bool = True,
               groups: np.ndarray | None = None) -> tuple[BpnnModel, dict[str, list[float]]]:
    """Train the BPNN on a PSO database (eq. 56-67).

    Args:
        starts, goals: (S, n, 3) request states; durations (S,); via_points (S, N, n, 3)
            best PSO via-points.
        domain: training domain to record (default: bounding box of the requests).
        progress: called as progress(epoch, train_loss, val_loss) each epoch.
        exemplars: also store the samples as the model's database exemplars (float32, about
            0.1 KiB each).
        groups: (S,) labels of samples that must fall on the same side of the validation
            split (:func:`validation_split`); default :func:`mirror_groups` of the requests,
            so that a mirror twin is never on the other side.
    Returns:
        (model, history) with history['train'], history['val'] MSE per epoch in
        normalised units.  The weights of the epoch with the lowest validation loss are kept.
    """
    import torch  # heavy (about 1 s): imported by training only, never by online inference

    t_start = time.perf_counter()
    starts = np.asarray(starts, float)
    goals = np.asarray(goals, float)
    durations = np.asarray(durations, float)
    S = starts.shape[0]
    inputs = np.stack([network_input(starts[i], goals[i], durations[i], n_via) for i in range(S)])
    x0 = inputs[:, 8 * arm.n:]
    scales = np.stack([motion_scale(starts[i], goals[i], durations[i], n_via).ravel()
                       for i in range(S)])
    targets = (np.asarray(via_points, float).reshape(S, -1) - x0) / scales
    in_norm, out_norm = MinMax.fit(inputs), MinMax.fit(targets)
    X = in_norm.forward(inputs)
    Y = out_norm.forward(targets)

    if groups is None:
        groups = mirror_groups(starts, goals, durations)
    val_idx, train_idx = validation_split(S, validation_fraction, seed, groups)
    n_val = val_idx.size

    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    dtype = torch.float64
    net = torch.nn.Sequential(torch.nn.Linear(X.shape[1], hidden), torch.nn.Tanh(),
                              torch.nn.Linear(hidden, Y.shape[1])).to(dtype)
    opt = torch.optim.Adam(net.parameters(), lr=learning_rate, weight_decay=weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs, eta_min=learning_rate * 0.01)
    Xt = torch.tensor(X[train_idx], dtype=dtype)
    Yt = torch.tensor(Y[train_idx], dtype=dtype)
    Xv = torch.tensor(X[val_idx], dtype=dtype)
    Yv = torch.tensor(Y[val_idx], dtype=dtype)
    loss_fn = torch.nn.MSELoss()
    history: dict[str, list[float]] = {"train": [], "val": []}
    best = (float("inf"), None)
    for epoch in range(epochs):
        net.train()
        perm = torch.randperm(Xt.shape[0], generator=gen)
        total = 0.0
        for b in range(0, Xt.shape[0], batch_size):
            idx = perm[b:b + batch_size]
            opt.zero_grad()
            loss = loss_fn(net(Xt[idx]), Yt[idx])
            loss.backward()
            opt.step()
            total += float(loss.detach()) * idx.numel()
        sched.step()
        net.eval()
        with torch.no_grad():
            train_loss = float(loss_fn(net(Xt), Yt))
            val_loss = float(loss_fn(net(Xv), Yv)) if n_val else train_loss
        history["train"].append(train_loss)
        history["val"].append(val_loss)
        if val_loss < best[0]:
            best = (val_loss, [p.detach().clone() for p in net.parameters()])
        if progress is not None:
            progress(epoch + 1, train_loss, val_loss)
        if max_seconds is not None and time.perf_counter() - t_start > max_seconds:
            break
    W1, b1, W2, b2 = (p.numpy().astype(np.float64) for p in best[1])
    model = BpnnModel(
        W1=np.ascontiguousarray(W1.T), b1=b1, W2=np.ascontiguousarray(W2.T), b2=b2,
        input_norm=in_norm, output_norm=out_norm, arm_fingerprint=arm.fingerprint(),
        stiffness_formula=arm.stiffness_formula, n_joints=arm.n, n_via=n_via,
        domain=domain if domain is not None else domain_from_samples(starts, goals, durations),
        dataset={"size": int(S), "sha256": dataset_hash(inputs, targets)},
        # every sample (validation included) as an exemplar: the planner's memory of the database
        exemplar_keys=X[:, exemplar_key_index(in_norm, arm.n)] if exemplars else None,
        exemplar_outputs=Y if exemplars else None,
        training={"epochs_run": len(history["train"]), "best_val_loss": best[0],
                  "final_train_loss": history["train"][-1], "final_val_loss": history["val"][-1],
                  "validation_size": int(n_val), "validation_split": "by mirror group",
                  "hidden": hidden, "learning_rate": learning_rate,
                  "batch_size": batch_size, "seed": seed,
                  "wall_time": time.perf_counter() - t_start})
    return model, history


def finetune_bpnn(model: BpnnModel, arm: ArmParameters, starts: np.ndarray, goals: np.ndarray,
                  durations: np.ndarray, *, steps: int = 60, batch_size: int = 64,
                  learning_rate: float = 3e-4, paper_weight: float = 0.6,
                  coupled_dt: float = 4e-3, seed: int = 0,
                  validation: np.ndarray | None = None, workers: int = 1,
                  progress: Callable[[int, float], None] | None = None,
                  max_seconds: float | None = None) -> tuple[BpnnModel, list[float]]:
    """Fine-tune a trained network on the objective itself, not on the PSO targets.

    Beyond the paper.  The PSO optimum is flat along some via-point directions, so the
    MSE fit averages neighbours' optima; what matters online is the J of the network's
    own plan.  Each step takes a mini-batch of requests, computes the gradient of the
    PSO polish's blended cost  C = w J/J_qc (paper) + (1 - w) J/J_qc (coupled) + a linear
    joint-limit penalty (:func:`flexarm_planner.physics.cost.blended_cost`)  with respect to
    the network's via-points by forward differences (one batched call per model), and
    back-propagates g . OU(weights) through the network (Adam).  Returns the model with
    the weights of the checkpoint (every 10 steps) with the lowest mean C over the
    ``validation`` requests, and that C history (entry 0: before fine-tuning).  The
    normalisation is unchanged.

    Args:
        validation: indices of requests held out of the mini-batches and used to choose the
            checkpoint (None: all requests serve for both).
        workers: threads computing the per-request gradients (the compiled objectives
            release the GIL; timings in docs/training.md).
    """
    import torch  # heavy: imported by training only, never by online inference

    t_start = time.perf_counter()
    S = starts.shape[0]
    n, N = model.n_joints, model.n_via
    inputs = np.stack([network_input(starts[i], goals[i], durations[i], N) for i in range(S)])
    X0 = inputs[:, 8 * n:].reshape(S, N, n, 3)
    scales = np.stack([motion_scale(starts[i], goals[i], durations[i], N) for i in range(S)])
    span = model.output_norm.half_span
    Xin = torch.tensor(model.input_norm.forward(inputs))

    def cost(i: int, X: np.ndarray) -> np.ndarray:
        """C of via-point sets X (B, N, n, 3) for request i (entry 0 of X: X0)."""
        times, coeffs = via_point_coefficients(starts[i], goals[i], X, durations[i])
        Jp = objective_batch(arm, times, coeffs)
        Jc = coupled_objective_batch(arm, times, coeffs, coupled_dt)
        if Jp[0] <= 1e-9 or Jc[0] <= 1e-9:  # no motion, nothing to suppress
            return np.ones(X.shape[0])
        return blended_cost(paper_weight, Jp, Jp[0], Jc, Jc[0],
                            limit_violation(arm, coeffs, durations[i]), FINETUNE_LIMIT_WEIGHT,
                            FINETUNE_LIMIT_POWER)

    net = torch.nn.Sequential(torch.nn.Linear(model.W1.shape[0], model.W1.shape[1]),
                              torch.nn.Tanh(),
                              torch.nn.Linear(model.W1.shape[1], model.W2.shape[1])).double()
    with torch.no_grad():
        net[0].weight.copy_(torch.tensor(model.W1.T))
        net[0].bias.copy_(torch.tensor(model.b1))
        net[2].weight.copy_(torch.tensor(model.W2.T))
        net[2].bias.copy_(torch.tensor(model.b2))
    opt = torch.optim.Adam(net.parameters(), lr=learning_rate)
    rng = np.random.default_rng(seed)

    def via_of(out: np.ndarray, idx: np.ndarray) -> np.ndarray:
        ad = model.output_norm.inverse(out).reshape(len(idx), N, n, 3)
        return X0[idx] + ad * scales[idx]

    if validation is None:
        val_idx = train_idx = np.arange(S)
    else:
        val_idx = np.unique(np.asarray(validation, dtype=int))
        train_idx = np.setdiff1d(np.arange(S), val_idx)
        if train_idx.size == 0 or val_idx.size == 0:
            raise ValueError("fine-tuning needs requests both to train on and to validate on")
    pool = ThreadPoolExecutor(max(1, int(workers))) if workers > 1 else None

    def map_(f: Callable, items) -> list:
        return list(pool.map(f, items)) if pool is not None else [f(x) for x in items]

    def mean_cost() -> float:
        with torch.no_grad():
            out = net(Xin[val_idx]).numpy()
        via = via_of(out, val_idx)
        return float(np.mean(map_(lambda b: cost(val_idx[b], np.stack([X0[val_idx[b]], via[b]]))[1],
                                  range(len(val_idx)))))

    eps = 1e-7
    D = N * n * 3

    def gradient(i: int, v: np.ndarray) -> np.ndarray:
        """dC/dX at the network's via-points v (N, n, 3) of request i, forward differences."""
        h = eps * np.maximum(np.abs(scales[i]).ravel(), 1e-9)
        P = np.concatenate([X0[i][None], v[None], (v.ravel() + np.diag(h)).reshape(D, N, n, 3)])
        c = cost(i, P)
        return (c[2:] - c[1]) / h

    try:
        history = [mean_cost()]
        best = (history[0], [p.detach().clone() for p in net.parameters()])
        for step in range(steps):
            idx = rng.choice(train_idx, size=min(batch_size, train_idx.size), replace=False)
            out = net(Xin[idx])
            via = via_of(out.detach().numpy(), idx)
            grads = np.stack(map_(lambda b: gradient(idx[b], via[b]), range(len(idx))))
            # dC/d(out) = dC/dX * dX/d(out); dX/d(out) = span * scale (min-max inverse, motion scale)
            g_out = grads * (span[None, :] * scales[idx].reshape(len(idx), -1))
            opt.zero_grad()
            (out * torch.tensor(g_out)).sum().div(len(idx)).backward()
            opt.step()
            if (step + 1) % 10 == 0 or step + 1 == steps:
                c_all = mean_cost()
                history.append(c_all)
                if c_all < best[0]:
                    best = (c_all, [p.detach().clone() for p in net.parameters()])
                if progress is not None:
                    progress(step + 1, c_all)
            if max_seconds is not None and time.perf_counter() - t_start > max_seconds:
                break
    finally:
        if pool is not None:
            pool.shutdown()
    W1, b1, W2, b2 = (p.numpy().astype(np.float64) for p in best[1])
    tuned = dataclasses.replace(model, W1=np.ascontiguousarray(W1.T), b1=b1,
                                W2=np.ascontiguousarray(W2.T), b2=b2,
                                training=dict(model.training, finetune_steps=steps,
                                              finetune_cost_before=history[0],
                                              finetune_cost_after=best[0],
                                              finetune_seconds=time.perf_counter() - t_start))
    return tuned, history


def mirror_augment(arm: ArmParameters, starts: np.ndarray, goals: np.ndarray,
                   durations: np.ndarray, via_points: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The database plus the mirror image theta -> -theta of each sample (beyond the paper).

    A planar arm without gravity is symmetric under reflection: M(-theta) = M(theta) and
    tau(-theta, -omega, -alpha) = -tau, so the mirror image of a plan has the same J under
    both the paper's and the coupled model, and the mirror of an optimal plan is optimal for
    the mirrored request (test_bpnn_mirror_symmetry).  Mirrors that leave the joint limits,
    or repeat a request already present (the symmetric 7^3 grid), are left out.

    Shapes as :func:`train_bpnn`; returns the augmented (starts, goals, durations, via_points).
    """
    starts, goals, durations, via_points = (np.asarray(a, float) for a in
                                            (starts, goals, durations, via_points))
    ms, mg, mv = -starts, -goals, -via_points
    inside = np.ones(len(goals), dtype=bool)
    for pos in (ms[..., 0], mg[..., 0], mv[..., 0]):
        axes = tuple(range(1, pos.ndim))
        inside &= np.all((pos >= arm.lower) & (pos <= arm.upper), axis=axes)

    seen = {_request_key(s, g, d) for s, g, d in zip(starts, goals, durations)}
    new = []
    for i in np.nonzero(inside)[0]:
        k = _request_key(ms[i], mg[i], durations[i])
        if k not in seen:
            seen.add(k)
            new.append(i)
    new = np.asarray(new, dtype=int)
    return (np.concatenate([starts, ms[new]]), np.concatenate([goals, mg[new]]),
            np.concatenate([durations, durations[new]]), np.concatenate([via_points, mv[new]]))
