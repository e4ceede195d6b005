"""Shallow BPNN that predicts the via-point correction online (paper Sec. III.C, eq. 56-67).

Input IN = [Q, X0] ((8 + 3N) n = 51 values for the paper's arm), one hidden
layer of 256 tanh units, linear output ADN = the normalised adjustment
AD = X_pso - X0 (3 n N = 27 values).  Final via-points OU = X0 + AD (Fig. 13).
Beyond the paper, AD is divided by the motion's size (:func:`motion_scale`) before
the min-max normalisation, so that small and large moves are learned equally well.
Every input and output feature is min-max normalised to [-1, 1] with the
training set's statistics (constant features map to 0), stored with the model.

Two input kinds (:data:`INPUT_KINDS`): the paper's IN = [Q, X0] above, trained on a PSO
database (:mod:`flexarm_planner.trainer.train`, mini-batch Adam on the MSE, eq. 62-67), and
the ``general`` network of the shipped model: the request in the arm's own coordinates
(:func:`general_input`: no joint-1 start angle, mirror-odd, modal phases), rest-to-rest
anywhere in the joint limits and 0.5-2.5 s, trained on the objective itself
(:mod:`flexarm_planner.trainer.amortized`).  Online inference is numpy (two small matrix
products: faster than torch for one request).

Database exemplars (beyond the paper): the model file also keeps its training set as
(request key, normalised target) pairs, float32.  Online, the corrections of the requests
nearest to the new one are transferred to it (:meth:`BpnnModel.nearest_via_points`) and
scored beside the network's own (:class:`flexarm_planner.planning.planner.Planner`): the network
interpolates smoothly, the exemplars keep the database's sharp features (measured on two
development sets by benchmarks/exemplar_ablation.py; docs/planning.md).

Several heads (beyond the paper; ``BpnnModel.heads``, general models): the output layer holds
H corrections per request, trained winner-takes-all (:mod:`flexarm_planner.trainer.amortized`),
so that each head can stay smooth while together they cover the several basins the optimum
jumps between across the domain; the planner scores every head and keeps the best (head 1 is
the primary: the one :meth:`BpnnModel.predict_via_points` answers and the line search scales).

A payload input (beyond the paper; ``BpnnModel.payload_input``, general models trained with
``payload_upper`` > 0): the request's tip payload (kg besides the arm file's) is the network's
last input and its modal phases are those of the arm carrying it, so that the model plans the
payloads of its :attr:`BpnnModel.payload_range`; models without it (the shipped one) read no
payload and plan the arm as trained.

Model file: a ``.npz`` (zip with CRC, so truncation is detected) holding the
weights, the normalisation, the exemplars (optional) and a JSON ``meta`` entry: format
version, arm fingerprint, stiffness formula, n_via, training domain, dataset size and
hash, training losses and the command that made it.
No ROS imports.
"""
from __future__ import annotations

import dataclasses
import functools
import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from flexarm_planner.errors import ConfigurationError
from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.precompiled import nearest_rows_kernel
from flexarm_planner.planning.normalisation import MinMax
from flexarm_planner.planning.qc import (modal_phase, motion_scale, request_features,
                                         x0_via_points)
from flexarm_planner.serialization import jsonable

__all__ = ["FORMAT_VERSION", "READABLE_VERSIONS", "ModelFileError", "BpnnModel", "network_input",
           "general_input", "arm_carrying", "INPUT_KINDS", "MinMax", "exemplar_key_index",
           "shipped_model_for", "shipped_payload_model_for"]

FORMAT_VERSION = 4  # 2: targets divided by motion_scale; 3: the input kind; 4: heads
#: versions this flexarm reads (2: the paper's inputs, written before the input kinds; 3: one
#: head, written before the heads)
READABLE_VERSIONS = (2, 3, 4)

#: The network inputs a model can take (``BpnnModel.inputs``):
#: ``paper``: IN = [Q, X0] ((8 + 3 N) n values, eq. 56), the paper's network;
#: ``general``: the request in the arm's own coordinates, 2 n values (:func:`general_input`).
INPUT_KINDS = ("paper", "general")


#: the command that trains a model for an arm, named where a model is refused for an arm
TRAIN_COMMAND = "flexarm train general --arm ARM_FILE --model models/my_arm.npz"


def shipped_model_for(arm: ArmParameters, path: str | Path) -> tuple["BpnnModel | None", str]:
    """The shipped model at ``path`` if it was trained for ``arm``, else None and why (a
    warning: the planner then plans qc and pso, and refuses bpnn).  A model file that is there
    but unreadable raises ModelFileError."""
    return _shipped_for(arm, path, "model",
                        f"method 'bpnn' is disabled until one is trained (`{TRAIN_COMMAND}`) or "
                        "given", "method 'bpnn' is disabled")


def shipped_payload_model_for(arm: ArmParameters,
                              path: str | Path) -> tuple["BpnnModel | None", str]:
    """The shipped payload model at ``path`` (the planner's ``payload_model``) if it was
    trained for ``arm``, else None and why (a warning: the planner's model then plans the
    requests carrying a payload too, outside its payload range with the seeded short PSO).  A
    model file that is there but unreadable raises ModelFileError."""
    without = ("bpnn requests carrying a payload are planned with the planner's model (outside "
               "its payload range: the seeded short PSO, with a warning)")
    return _shipped_for(arm, path, "payload model", without, without)


def _shipped_for(arm: ArmParameters, path: str | Path, name: str, if_missing: str,
                 if_other_arm: str) -> tuple["BpnnModel | None", str]:
    """The shipped ``name`` (model or payload model) at ``path`` if it was trained for ``arm``,
    else None and why, ending in what follows (``if_missing``, ``if_other_arm``)."""
    path = Path(path)
    if not path.is_file():
        return None, f"no shipped {name} ({path} does not exist): {if_missing}"
    model = BpnnModel.load(path)
    try:
        model.check_arm(arm)
    except ModelFileError as exc:
        return None, f"the shipped {name} {path.name} is not for this arm ({exc}): {if_other_arm}"
    return model, ""


class ModelFileError(ConfigurationError):
    """A model file that is missing, corrupt, of another format version, or for another arm."""


def network_input(start: np.ndarray, goal: np.ndarray, duration: float, n_via: int = 3) -> np.ndarray:
    """IN = [Q, X0] flattened, ((8 + 3 N) n,), for (n, 3) start and goal states."""
    q = request_features(start, goal, duration)
    x0 = x0_via_points(start, goal, duration, n_via)
    return np.concatenate([q.ravel(), x0.ravel()])


def general_input(features: np.ndarray, arm: ArmParameters | None = None,
                  payload: float | None = None) -> np.ndarray:
    """The general network's input from Q (..., n, 8) (eq. 46): (..., 2 n) =
    [theta_0 of joints 2..n, theta_f - theta_0 of joints 1..n, T], and with ``arm`` also
    [sin Phi, cos Phi] (..., 4 n in all) of each joint's modal phase over the motion
    (:func:`~flexarm_planner.planning.qc.modal_phase`), and with ``payload`` (kg at the tip
    besides ``arm``'s payload, one for all the requests) that payload last (one more value);
    the modal phases are then those of ``arm`` carrying it.

    The planar arm has no gravity, so both models are unchanged by a common shift of joint
    1 (its start angle is left out) and by the mirror theta -> -theta (the network is odd in
    the angles, :attr:`BpnnModel.symmetric`).  Only rest-to-rest requests are in a general
    model's domain, so the boundary rates are not inputs."""
    q = np.asarray(features, dtype=float)
    base = [q[..., 1:, 0], q[..., :, 4] - q[..., :, 0], q[..., :1, 7]]
    if arm is not None:
        carrying = arm if payload is None else arm_carrying(arm, float(payload))
        phi = modal_phase(carrying, q[..., :, 0], q[..., :, 4], q[..., 0, 7])
        base += [np.sin(phi), np.cos(phi)]
    if payload is not None:
        base.append(np.full(q.shape[:-2] + (1,), float(payload)))
    return np.concatenate(base, axis=-1)


@functools.lru_cache(maxsize=32)
def arm_carrying(arm: ArmParameters, payload: float) -> ArmParameters:
    """``arm`` carrying ``payload`` kg at its tip besides its own payload (``arm`` itself for
    0), as :meth:`~flexarm_planner.planning.planner.Planner.for_payload` makes it; the last
    arms made are kept (a payload model's modal phases need one per request)."""
    return arm if payload == 0.0 else dataclasses.replace(arm, payload=arm.payload + payload)


def exemplar_key_index(input_norm: MinMax, n_joints: int) -> np.ndarray:
    """Indices into IN of the request features Q (the first 8 n) that vary over the training
    set: the coordinates of the exemplar search (constant ones carry no distance)."""
    return np.nonzero(input_norm.half_span[:8 * n_joints] > 0)[0]


@dataclasses.dataclass
class BpnnModel:
    """Trained network and everything needed to use it safely.

    Weights: W1 (I, H), b1 (H,), W2 (H, heads * O), b2 (heads * O,) (head k's outputs are
    columns k O .. (k + 1) O - 1).  ``domain`` holds the
    training domain: ``start_lower/upper`` (n, 3), ``goal_lower/upper`` (n, 3),
    ``duration_lower/upper`` (s), and optionally ``payload_lower/upper`` (kg carried at the
    tip besides the arm file's payload; absent: 0, the network knows the arm as trained)."""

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
    #: corrections per request (the output layer's blocks of O = 3 N n; ``general`` only for
    #: more than one): the planner scores each, head 1 is the primary
    heads: int = 1
    #: the request's tip payload (kg besides the arm file's) is the last input (``general``
    #: only; its modal phases are then the arm's carrying it); False: no payload input
    payload_input: bool = False

    def __post_init__(self) -> None:
        if int(self.heads) < 1 or (self.heads > 1 and self.inputs != "general"):
            raise ValueError(f"heads must be >= 1 (more than one for a general network only), "
                             f"got {self.heads}")
        self.heads = int(self.heads)
        if self.phase_arm is not None and self.phase_arm.fingerprint() != self.arm_fingerprint:
            raise ValueError("the model's phase arm is not the arm it was trained for")
        if self.inputs not in INPUT_KINDS:
            raise ValueError(f"network inputs must be one of {INPUT_KINDS}, got {self.inputs!r}")
        if self.symmetric and self.inputs != "general":
            raise ValueError("only a general network can be mirror-symmetric")
        self.payload_input = bool(self.payload_input)
        if self.payload_input and self.inputs != "general":
            raise ValueError("only a general network can have the payload input")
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
            O = self.W2.shape[1] // self.heads
            if (self.exemplar_keys.shape != (E, K) or self.exemplar_outputs.shape != (E, O)
                    or E == 0):
                raise ValueError(f"exemplars: keys {self.exemplar_keys.shape} and outputs "
                                 f"{self.exemplar_outputs.shape}, expected (E, {K}) and (E, {O})")

    @property
    def n_exemplars(self) -> int:
        return 0 if self.exemplar_keys is None else int(self.exemplar_keys.shape[0])

    # ------------------------------------------------------------------ inference
    def predict_normalised(self, features: np.ndarray) -> np.ndarray:
        """ADN for normalised inputs (..., I) -> (..., heads * O) (every head's)."""
        if self.symmetric:
            a = self._angles
            za = features[..., :a] @ self.W1[:a]
            zt = features[..., a:] @ self.W1[a:] + self.b1
            return 0.5 * (np.tanh(zt + za) - np.tanh(zt - za)) @ self.W2
        return np.tanh(features @ self.W1 + self.b1) @ self.W2 + self.b2

    def predict_adjustment(self, features: np.ndarray) -> np.ndarray:
        """AD / motion_scale of the primary head for raw inputs (..., I) (IN, or
        :func:`general_input`) -> (..., O)."""
        return self._adjustments(features)[..., 0, :]

    def _adjustments(self, features: np.ndarray) -> np.ndarray:
        """AD / motion_scale of every head for raw inputs (..., I) -> (..., heads, O)."""
        adn = self.predict_normalised(self.input_norm.forward(features))
        return self.output_norm.inverse(adn.reshape(adn.shape[:-1] + (self.heads, -1)))

    def network_input(self, features: np.ndarray, x0: np.ndarray, *,
                      payload: float = 0.0) -> np.ndarray:
        """This model's raw input for a request's Q (n, 8) and X0 (N, n, 3): IN = [Q, X0]
        (``paper``) or :func:`general_input` (``general``, with the request's ``payload`` kg
        if the model has the payload input; read by no other model), (I,)."""
        if self.inputs == "general":
            return general_input(features, self.phase_arm,
                                 float(payload) if self.payload_input else None)
        return np.concatenate([features.ravel(), x0.ravel()])

    def predict_via_points(self, features: np.ndarray, x0: np.ndarray,
                           scale: np.ndarray, *, payload: float = 0.0) -> np.ndarray:
        """OU = X0 + AD * scale, (N, n, 3), for one request (Fig. 13): its features Q (n, 8),
        X0 (N, n, 3) and motion scale (N, n, 3) (as :class:`PlanRequest` holds them), and its
        payload, kg (:meth:`network_input`)."""
        return self._heads_from_input(self.network_input(features, x0, payload=payload), x0,
                                      scale)[0]

    def _heads_from_input(self, raw: np.ndarray, x0: np.ndarray,
                          scale: np.ndarray) -> np.ndarray:
        """OU = X0 + AD * scale of every head from the raw network input (I,), (heads, N, n, 3)."""
        return x0 + self._adjustments(raw).reshape((self.heads,) + x0.shape) * scale

    def request_key(self, start: np.ndarray, goal: np.ndarray, duration: float, *,
                    payload: float = 0.0) -> np.ndarray:
        """The request's coordinates in the exemplar search, (K,): its normalised request
        features Q (eq. 46, 60), only those that vary in the training set, as
        :attr:`exemplar_keys` stores the training requests (a general model: its inputs,
        with ``payload`` kg as :meth:`network_input`)."""
        return self._exemplar_query(request_features(start, goal, duration), payload)

    def _exemplar_query(self, features: np.ndarray, payload: float) -> np.ndarray:
        """The normalised exemplar coordinates (K,) of a request's Q (n, 8) and payload, kg."""
        q = (self.network_input(features, None, payload=payload) if self.inputs == "general"
             else features.ravel())
        return self._query_of(q)

    def _query_of(self, raw: np.ndarray) -> np.ndarray:
        """The exemplar coordinates (K,) from the raw network input (or, for a ``paper``
        model, its first part Q: the key features index into it)."""
        return self.input_norm.forward_subset(raw[self._key_index], self._key_index)

    def via_points(self, start: np.ndarray, goal: np.ndarray, duration: float, *,
                   payload: float = 0.0) -> np.ndarray:
        """OU (N, n, 3) for the (n, 3) states ``start``, ``goal``, ``duration`` s and
        ``payload`` kg (:meth:`predict_via_points` with the derived values computed here)."""
        x0 = x0_via_points(start, goal, duration, self.n_via)
        return self.predict_via_points(request_features(start, goal, duration), x0,
                                       motion_scale(start, goal, duration, self.n_via),
                                       payload=payload)

    def nearest_via_points(self, features: np.ndarray, x0: np.ndarray, scale: np.ndarray,
                           k: int, radius: float | None = None, *,
                           payload: float = 0.0) -> np.ndarray:
        """The corrections of the ``k`` training requests nearest to this one, transferred to
        it: X0 + AD_e * scale, (k', N, n, 3) with k' = min(k, exemplars), nearest first
        (Euclidean in the normalised request features Q (n, 8), or the general inputs; empty
        without exemplars); with ``radius``, only those at most that far.

        AD / motion_scale is what the network learns (nearly invariant to the move's size),
        so a neighbour's normalised correction is a candidate for this request too; the
        planner scores it like the network's and keeps the better (``payload``: the
        request's, kg, a coordinate of a payload model's search)."""
        if self.exemplar_keys is None or k <= 0:
            return np.empty((0,) + x0.shape)
        return self._nearest_to(self._exemplar_query(features, payload), x0, scale, k, radius)

    def head_via_points(self, features: np.ndarray, x0: np.ndarray,
                        scale: np.ndarray, *, payload: float = 0.0) -> np.ndarray:
        """OU = X0 + AD * scale of every head, (heads, N, n, 3), the primary first (arguments
        as :meth:`predict_via_points`)."""
        return self._heads_from_input(self.network_input(features, x0, payload=payload), x0,
                                      scale)

    def proposals(self, features: np.ndarray, x0: np.ndarray, scale: np.ndarray, k: int,
                  radius: float | None = None, *,
                  payload: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`head_via_points` and :meth:`nearest_via_points` of one request (its payload
        ``payload`` kg), the network input computed once (the planner's online path):
        (heads, N, n, 3), (k', N, n, 3)."""
        raw = self.network_input(features, x0, payload=payload)
        via = self._heads_from_input(raw, x0, scale)
        if self.exemplar_keys is None or k <= 0:
            return via, np.empty((0,) + x0.shape)
        return via, self._nearest_to(self._query_of(raw), x0, scale, k, radius)

    def _nearest_to(self, query: np.ndarray, x0: np.ndarray, scale: np.ndarray, k: int,
                    radius: float | None) -> np.ndarray:
        near = np.empty(min(int(k), self.n_exemplars), dtype=np.int64)
        nearest_rows_kernel(self.exemplar_keys, query, near)
        if radius is not None:
            dist = np.sqrt(np.sum((self.exemplar_keys[near] - query) ** 2, axis=1))
            near = near[dist <= radius]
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
    @property
    def payload_range(self) -> tuple[float, float]:
        """(lowest, highest) request payload the model was trained for, kg (0, 0: none)."""
        d = self.domain
        return float(d.get("payload_lower", 0.0)), float(d.get("payload_upper", 0.0))

    def domain_violations(self, start: np.ndarray, goal: np.ndarray, duration: float,
                          tolerance: float = 1e-6, payload: float = 0.0) -> list[str]:
        """Human-readable reasons why a request (with ``payload`` kg at the tip besides the
        arm file's) lies outside the training domain (empty: inside)."""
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
        lo, hi = self.payload_range
        if not lo - tolerance <= payload <= hi + tolerance:
            out.append(f"payload {payload:.6g} kg is outside the model's payload range "
                       f"[{lo:.6g}, {hi:.6g}] kg")
        return out

    def check_arm(self, arm: ArmParameters) -> None:
        """Raise ModelFileError unless the model was trained for ``arm`` (the message names
        the command that trains one)."""
        if arm.n != self.n_joints:
            raise ModelFileError(f"model is for a {self.n_joints}-joint arm, this arm has "
                                 f"{arm.n}; train a model for this arm with `{TRAIN_COMMAND}`")
        if arm.fingerprint() != self.arm_fingerprint:
            raise ModelFileError(
                f"model was trained for arm {self.arm_fingerprint} (stiffness formula "
                f"{self.stiffness_formula}), this arm is {arm.fingerprint()} (stiffness formula "
                f"{arm.stiffness_formula}); train a model for this arm with `{TRAIN_COMMAND}`")

    # ------------------------------------------------------------------ file format
    def meta(self) -> dict[str, Any]:
        """The file's JSON header; a model is always written in this version's format
        (:data:`FORMAT_VERSION`), whatever version it was read from."""
        return {"format": "flexarm-bpnn", "format_version": FORMAT_VERSION,
                "arm_fingerprint": self.arm_fingerprint,
                "stiffness_formula": self.stiffness_formula, "n_joints": self.n_joints,
                "n_via": self.n_via, "hidden": int(self.W1.shape[1]),
                "domain": jsonable(self.domain), "dataset": jsonable(self.dataset),
                "training": jsonable(self.training), "inputs": self.inputs,
                "symmetric": bool(self.symmetric), "heads": self.heads,
                "payload_input": self.payload_input,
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
        payload_input = meta.get("payload_input", False)  # absent: written before the option
        if not isinstance(payload_input, bool):
            raise ModelFileError(f"model file {path}: payload_input must be true or false, got "
                                 f"{payload_input!r}")
        expected_in = ((8 + 3 * n_via) * n_joints if inputs == "paper"
                       else (4 if phase_arm is not None else 2) * n_joints + payload_input)
        heads = meta.get("heads", 1)
        if not isinstance(heads, int) or heads < 1:
            raise ModelFileError(f"model file {path}: heads must be a positive integer, got "
                                 f"{heads!r}")
        if W1.shape[0] != expected_in or W2.shape[1] != 3 * n_via * n_joints * heads:
            raise ModelFileError(f"model file {path}: weight shapes {W1.shape}, {W2.shape} do not "
                                 f"match a {n_joints}-joint arm with {n_via} via-points and "
                                 f"{heads} head{'s' if heads > 1 else ''}")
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
                        symmetric=bool(meta.get("symmetric", False)), phase_arm=phase_arm,
                        heads=heads, payload_input=payload_input)
        except ValueError as exc:
            raise ModelFileError(f"model file {path}: {exc}") from None
        if arm is not None:
            model.check_arm(arm)
        return model
